"""The README stays a user's page: short, the two fresh-machine commands first, no work diary in the docs."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = [README, *sorted((ROOT / "docs").glob("*.md"))]
MAX_README_LINES = 300


def commands_in_bash_blocks(text: str) -> list[str]:
    """The command lines of the ```bash blocks of a Markdown text, in order, comments stripped."""
    commands = []
    for block in re.findall(r"^```bash\n(.*?)^```", text, flags=re.MULTILINE | re.DOTALL):
        for line in block.splitlines():
            command = line.split("#", 1)[0].strip()
            if command:
                commands.append(command)
    return commands


def test_readme_is_at_most_300_lines():
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n <= MAX_README_LINES, f"README.md has {n} lines (at most {MAX_README_LINES})"


def test_docs_carry_no_session_or_issue_numbers():
    pattern = re.compile(r"\b(session|issue)s? #?\d", re.IGNORECASE)
    hits = [
        f"{path.relative_to(ROOT)}:{i}: {line.strip()}"
        for path in DOCS
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if pattern.search(line)
    ]
    assert not hits, "work-diary references in the docs:\n" + "\n".join(hits)


def test_first_two_commands_are_make_demo_and_make_test():
    assert commands_in_bash_blocks(README.read_text(encoding="utf-8"))[:2] == ["make demo", "make test"]


def test_ci_runs_make_test():
    lines = [line.split("#", 1)[0].strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert "make test" in lines


def test_commands_in_bash_blocks_reads_blocks_in_order():
    text = "intro\n```bash\n# a comment\nmake demo  # x\n\nmake test\n```\n```python\nprint(1)\n```\n"
    assert commands_in_bash_blocks(text) == ["make demo", "make test"]
