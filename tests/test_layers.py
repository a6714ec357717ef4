"""Imports run one way through the stages, no module imports itself back, and no room is too large.

The stages, bottom to top (a module may import its own layer and the layers below it, never above):

0. ``record``: the simulated world, the scripted experts and the language of an episode:
   ``policies_free_scripts``, ``dataset_builder.world``/``tasks``/``language`` and what runs one episode
   (``episode``, ``conditions``, ``faults``, ``failure_reading``, ``seeding``) and the CLI helpers
   (``cli``).
1. ``dataset``: a recording as a LeRobotDataset and its checks: every other ``dataset_builder`` module
   (``recorder``, ``distributed``, ``features``, ``validate``, ...) and the dataset card
   (``cards.dataset_card``, ``cards.language_summary``), which the recorder writes after every run.
2. ``loader``: ``robodesc.data`` (episodes, caches, grounding, the vocabulary, the frozen region
   backbone whose features the loader caches) and ``robodesc.constants``/``checksums``.
3. ``model``: ``robodesc.models``.
4. ``run``: training, evaluation and what uses a trained model (every other ``robodesc`` module:
   ``train``, ``evaluate``, ``metrics``, ``study``, ``annotate``, ``describe``, ``steps``, ...).
5. ``publish``: the model card, the Hub (``robodesc.hub``, ``dataset_builder.push``), the commands that
   chain the stages (``dataset_builder.record``, which may push; ``robodesc.release``, ``robodesc.demo``),
   and ``bench``/``scripts``.

Every import counts, at module level or inside a function (a lazy import is still a dependency). An
import names the module it reads: ``from a.b import c`` is ``a.b.c`` where that is a module, else ``a.b``.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("policies_free_scripts", "dataset_builder", "cards", "robodesc", "bench", "scripts")

# (layer, module prefixes), bottom first. A module belongs to the layer of its longest matching prefix.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (
        "record",
        (
            "policies_free_scripts",
            "dataset_builder.__init__",
            "dataset_builder.world",
            "dataset_builder.tasks",
            "dataset_builder.language",
            "dataset_builder.episode",
            "dataset_builder.conditions",
            "dataset_builder.faults",
            "dataset_builder.failure_reading",
            "dataset_builder.seeding",
            "dataset_builder.cli",
        ),
    ),
    ("dataset", ("dataset_builder", "cards.__init__", "cards.dataset_card", "cards.language_summary")),
    ("loader", ("robodesc.__init__", "robodesc.constants", "robodesc.checksums", "robodesc.data")),
    ("model", ("robodesc.models",)),
    ("run", ("robodesc",)),
    (
        "publish",
        (
            "cards.model_card",
            "robodesc.hub",
            "robodesc.release",
            "robodesc.demo",
            "dataset_builder.push",
            "dataset_builder.record",
            "bench",
            "scripts",
        ),
    ),
)
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 80

# Known violations in files that another change is editing, each with its fix. Every other violation
# fails, and so does an entry here that is gone (remove it then).
PENDING_EDGES: dict[tuple[str, str], str] = {}
PENDING_OVERSIZED: dict[tuple[str, str], str] = {}


# ------------------------------------------------------------------------------------------------ checker
def module_files(root: Path = REPO, packages: Iterable[str] = PACKAGES) -> dict[str, Path]:
    """Dotted module name -> file of every Python module below ``packages``; a package is ``pkg.__init__``."""
    files = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            files[".".join(path.relative_to(root).with_suffix("").parts)] = path
    return files


def _target(name: str, modules: Iterable[str]) -> str | None:
    """The module of ``modules`` that importing ``name`` reads (a package is its ``__init__``)."""
    modules = set(modules)
    while name:
        for candidate in (name, f"{name}.__init__"):
            if candidate in modules:
                return candidate
        name = name.rpartition(".")[0]
    return None


def imports_of(module: str, source: str, modules: Iterable[str]) -> set[str]:
    """The modules of ``modules`` that ``module`` imports anywhere in ``source`` (functions included)."""
    modules = set(modules)
    package = module.split(".")[:-1]  # a package's __init__ and its submodules share the package
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package[: len(package) - node.level + 1]
                base = ".".join([*up, *([node.module] if node.module else [])])
            names = [
                f"{base}.{alias.name}" if _is_module(f"{base}.{alias.name}", modules) else base
                for alias in node.names
            ]
        else:
            continue
        found |= {t for t in (_target(n, modules) for n in names) if t and t != module}
    return found


def _is_module(name: str, modules: set[str]) -> bool:
    return name in modules or f"{name}.__init__" in modules


def import_graph(files: Mapping[str, Path]) -> dict[str, set[str]]:
    """Module -> the modules it imports, for every module of ``files``."""
    return {m: imports_of(m, path.read_text(), files) for m, path in files.items()}


def layer_of(module: str, layers=LAYERS) -> int:
    """Index in ``layers`` of the longest prefix that ``module`` (dotted) falls under."""
    best, best_len = None, -1
    for index, (_, prefixes) in enumerate(layers):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best_len:
                best, best_len = index, len(prefix)
    if best is None:
        raise KeyError(f"{module} is in no layer of tests/test_layers.py: add it to LAYERS")
    return best


def upward_imports(graph: Mapping[str, set[str]], layers=LAYERS) -> list[str]:
    """Every import of a module from a higher layer, as 'a (layer) -> b (layer)'."""
    names = [name for name, _ in layers]
    return [
        f"{m} ({names[layer_of(m, layers)]}) -> {t} ({names[layer_of(t, layers)]})"
        for m in sorted(graph)
        for t in sorted(graph[m])
        if layer_of(t, layers) > layer_of(m, layers)
    ]


def import_cycles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph.get(root, ()))))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    cycles.append(sorted(component))
    return cycles


def oversized(files: Mapping[str, Path], root: Path = REPO) -> dict[tuple[str, str | None], str]:
    """(path, function or None for the module) -> 'path:line: N lines' for every module over
    MAX_MODULE_LINES lines and every function over MAX_FUNCTION_LINES (``end_lineno - lineno + 1``)."""
    found = {}
    for path in files.values():
        source = path.read_text()
        rel = path.relative_to(root).as_posix()
        n_lines = len(source.splitlines())
        if n_lines > MAX_MODULE_LINES:
            found[rel, None] = f"{rel}: {n_lines} lines"
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    found[rel, node.name] = f"{rel}:{node.lineno} {node.name}: {length} lines"
    return found


# ------------------------------------------------------------------------------------------------ the repo
@pytest.fixture(scope="module")
def files() -> dict[str, Path]:
    return module_files()


@pytest.fixture(scope="module")
def graph(files) -> dict[str, set[str]]:
    return import_graph(files)


def test_every_module_is_in_a_layer(files):
    assert len(files) > 100
    for module in files:
        layer_of(module)


def test_no_module_imports_a_higher_layer(graph):
    assert sum(map(len, graph.values())) > 300  # the graph really was read
    assert upward_imports(graph) == []


def test_no_import_cycle_between_modules(graph):
    for source, target in PENDING_EDGES:
        assert target in graph[source], f"{source} -> {target} is gone: remove it from PENDING_EDGES"
    pruned = {m: {t for t in targets if (m, t) not in PENDING_EDGES} for m, targets in graph.items()}
    assert import_cycles(pruned) == []


def test_no_module_or_function_is_too_large(files):
    found = oversized(files)
    assert set(PENDING_OVERSIZED) <= set(found), "fixed: remove it from PENDING_OVERSIZED"
    assert [v for k, v in found.items() if k not in PENDING_OVERSIZED] == []


# ------------------------------------------------------------------------------------------------ the checker
TOY_LAYERS = (("low", ("pkg.low",)), ("high", ("pkg.high", "pkg.__init__")))


def test_checker_reads_every_kind_of_import():
    modules = {"pkg.__init__", "pkg.low", "pkg.high", "pkg.sub.__init__", "pkg.sub.leaf"}
    source = (
        "import pkg.high\n"
        "from . import low\n"
        "from .sub import leaf, NAME\n"
        "def f():\n"
        "    from pkg import sub\n"
        "    import json\n"
    )
    assert imports_of("pkg.low", source, modules) == {"pkg.high", "pkg.sub.leaf", "pkg.sub.__init__"}
    assert imports_of("pkg.sub.leaf", "from .. import high\nfrom . import NAME\n", modules) == {
        "pkg.high",
        "pkg.sub.__init__",
    }


def test_checker_finds_an_upward_import_even_inside_a_function(tmp_path):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "low.py").write_text("def f():\n    from pkg.high import g\n")
    (tmp_path / "pkg" / "high.py").write_text("from pkg import low\n\ndef g():\n    pass\n")
    graph = import_graph(module_files(tmp_path, ["pkg"]))
    assert graph["pkg.low"] == {"pkg.high"}
    assert upward_imports(graph, TOY_LAYERS) == ["pkg.low (low) -> pkg.high (high)"]
    assert import_cycles(graph) == [["pkg.high", "pkg.low"]]
    with pytest.raises(KeyError, match="pkg.other"):
        layer_of("pkg.other", TOY_LAYERS)


def test_checker_finds_cycles_and_only_cycles():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": {"e"}, "e": set(), "f": {"f", "e"}}
    assert import_cycles(graph) == [["a", "b", "c"]]
    assert import_cycles({"a": {"b"}, "b": set()}) == []
    assert import_cycles({"x": {"y"}, "y": {"x"}, "p": {"q"}, "q": {"p"}}) == [["p", "q"], ["x", "y"]]


def test_checker_finds_a_long_module_and_a_long_function(tmp_path):
    long_function = "def f():\n" + "    x = 1\n" * MAX_FUNCTION_LINES
    path = tmp_path / "big.py"
    path.write_text(long_function + "\n" * (MAX_MODULE_LINES - MAX_FUNCTION_LINES))
    assert oversized({"big": path}, tmp_path) == {
        ("big.py", None): f"big.py: {MAX_MODULE_LINES + 1} lines",
        ("big.py", "f"): f"big.py:1 f: {MAX_FUNCTION_LINES + 1} lines",
    }
    path.write_text("def f():\n" + "    x = 1\n" * (MAX_FUNCTION_LINES - 1))
    assert oversized({"big": path}, tmp_path) == {}
