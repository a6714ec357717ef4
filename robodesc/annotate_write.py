"""Writes an annotator's predictions into a copy of a dataset, then puts the copy in place in one rename.

What a dataset gains per episode (``apply``):

- the predicted sentence as a persistent language row of our own style ``PREDICTED_STYLE`` (registered
  with lerobot's ``EXTENDED_STYLES`` when this module is imported), beside the rows it had, which are
  kept; rows are written by lerobot's own ``LanguageColumnsWriter``, as ``dataset_builder.language_rows``
  writes the recorder's;
- the sentence as its ``task`` where it had none (an empty task string);
- ``PREDICTED_TAGS`` (the sentence's tags by the inverse engine, JSON) and ``PREDICTED_CONFIDENCE`` on
  every frame;
- ``meta/`` ``ANNOTATION_FILE`` (provenance: the checkpoint, the model, the source, versions) and
  ``JOURNAL_FILE`` (one line per annotated episode, what a rerun reads to skip it).

The copy (``stage``) is made beside the target: the videos are hard links (never written), every file
that changes is a real copy. ``commit`` swaps it with the target in one ``renameat2(RENAME_EXCHANGE)``
(or renames it there when the target is new), so a crash at any point leaves the old files whole.
"""

from __future__ import annotations

import ctypes
import errno
import json
import os
import shutil
import tempfile
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from lerobot.datasets import language as lerobot_language

from dataset_builder import features as F
from dataset_builder.language_rows import read_keyed_lines

PREDICTED_STYLE = "predicted_task"
PREDICTED_TAGS = "annotation.predicted_tags"  # JSON object: the predicted sentence's tags
PREDICTED_CONFIDENCE = "annotation.predicted_confidence"  # geometric mean token probability
ANNOTATION_FILE = "robodesc_annotation.json"
JOURNAL_FILE = "robodesc_annotation.jsonl"
FORMAT = "robodesc-annotation/1"
LINKED = ("videos", "images")  # never rewritten: hard-linked into the copy
for _styles in (lerobot_language.EXTENDED_STYLES, lerobot_language.PERSISTENT_STYLES):
    _styles.add(PREDICTED_STYLE)
lerobot_language.STYLE_REGISTRY.add(PREDICTED_STYLE)


def read_journal(path: Path) -> dict[int, dict]:
    """Episode index -> its prediction line in a journal file ({} without one; a cut last line skipped)."""
    return read_keyed_lines(path, "episode_index")


def append_journal(path: Path, lines: Iterable[dict]) -> None:
    """Appends prediction lines to a journal and syncs it (what survives a crash is what a rerun skips)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a", encoding="utf-8") as f:
        for line in lines:
            f.write(json.dumps(line, separators=(",", ":")) + "\n")
        f.flush()
        os.fsync(f.fileno())


def stage_copy(source: Path, stage: Path) -> None:
    """A copy of the dataset at ``source`` in ``stage``: videos and images hard-linked, the rest copied."""

    def link_or_copy(src: str, dst: str) -> None:
        if Path(src).relative_to(source).parts[0] in LINKED:
            try:
                os.link(src, dst)
                return
            except OSError:  # another filesystem, or links not allowed: a real copy
                pass
        shutil.copy2(src, dst)

    shutil.rmtree(stage, ignore_errors=True)
    shutil.copytree(source, stage, copy_function=link_or_copy, ignore=shutil.ignore_patterns("cache"))


def _exchange(a: Path, b: Path) -> None:
    """Swaps two paths atomically (Linux ``renameat2(RENAME_EXCHANGE)``).

    Raises:
        OSError: The system or filesystem cannot (ENOSYS, EINVAL), or the rename failed.
    """
    libc = ctypes.CDLL(None, use_errno=True)
    if not hasattr(libc, "renameat2"):
        raise OSError(errno.ENOSYS, "renameat2 is not available")
    at_fdcwd, rename_exchange = -100, 2
    if libc.renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"cannot exchange {a} and {b}: {os.strerror(err)}")


def commit(stage: Path, target: Path) -> None:
    """Puts the finished copy ``stage`` at ``target`` in one rename; the old target is then removed.

    Raises:
        OSError: The rename failed (the target is left as it was).
    """
    if not target.exists():
        os.rename(stage, target)
        return
    _exchange(stage, target)
    shutil.rmtree(stage, ignore_errors=True)  # the old files, now at the stage's path


def _write_table(table: pa.Table, path: Path) -> None:
    from lerobot.datasets.io_utils import write_table_one_row_group_per_episode

    tmp = path.with_suffix(path.suffix + ".tmp")
    write_table_one_row_group_per_episode(table, tmp)
    tmp.replace(path)


def _set_tasks(root: Path, preds: dict[int, dict]) -> dict[int, int]:
    """Gives the predicted sentence as task to every episode without one; returns episode -> task index."""
    import pandas as pd
    from lerobot.datasets.io_utils import load_tasks, write_tasks

    tasks = load_tasks(root)  # index: task string, column task_index
    new_index: dict[int, int] = {}
    for path in sorted((root / "meta" / "episodes").rglob("*.parquet")):
        table = pq.read_table(path)
        eps = table.column("episode_index").to_pylist()
        rows = table.column("tasks").to_pylist()
        changed = False
        for k, (e, names) in enumerate(zip(eps, rows, strict=True)):
            if e in preds and not any(str(n).strip() for n in names or []):
                sentence = preds[e]["sentence"]
                if sentence not in tasks.index:
                    tasks = pd.concat([tasks, pd.DataFrame({"task_index": [len(tasks)]}, index=[sentence])])
                new_index[e] = int(tasks.loc[sentence, "task_index"])
                rows[k], changed = [sentence], True
        if changed:
            col = table.schema.get_field_index("tasks")
            column = pa.array(rows, type=table.schema.field(col).type)
            _write_table(table.set_column(col, "tasks", column), path)
    if new_index:
        write_tasks(tasks, root)
    return new_index


def _staged_rows(table: pa.Table, start: int, n: int, pred: dict | None) -> tuple[list[dict], list[dict]]:
    """An episode's language rows as the writer stages them: kept ones, and ours in place of an old one."""
    persistent, events = [], []
    if F.LANGUAGE_PERSISTENT in table.column_names:
        rows = table.column(F.LANGUAGE_PERSISTENT)[start].as_py() or []
        persistent = [r for r in rows if r.get("style") != PREDICTED_STYLE]
    if F.LANGUAGE_EVENTS in table.column_names:
        stamps = table.column("timestamp").slice(start, n).to_pylist()
        for t, rows in zip(stamps, table.column(F.LANGUAGE_EVENTS).slice(start, n).to_pylist(), strict=True):
            events += [{**r, "timestamp": float(t)} for r in rows or []]
    if pred is not None:
        persistent.append(
            {"role": "assistant", "content": pred["sentence"], "style": PREDICTED_STYLE, "timestamp": 0.0,
             "camera": None, "tool_calls": None}
        )  # fmt: skip
    return persistent, events


def _record(table: pa.Table, path: Path, start: int, n: int, tasks: dict[int, str]):
    """The ``EpisodeRecord`` of rows ``start:start + n`` of a file, as ``iter_episodes`` reads it."""
    from lerobot.annotations.steerable_pipeline.reader import EpisodeRecord

    rows = table.slice(start, n)
    task = int(rows.column("task_index")[0].as_py()) if "task_index" in table.column_names else None
    return EpisodeRecord(
        episode_index=int(rows.column("episode_index")[0].as_py()),
        episode_task=tasks.get(task, "") if task is not None else "",
        frame_timestamps=tuple(rows.column("timestamp").to_pylist()),
        frame_indices=tuple(
            rows.column("frame_index").to_pylist()
            if "frame_index" in table.column_names
            else range(start, start + n)
        ),
        data_path=path,
        row_offset=start,
        row_count=n,
    )


def _write_frames(root: Path, preds: dict[int, dict], task_index: dict[int, int]) -> None:
    """Per-frame predicted tags and confidence, new task indices, and the language rows, in the data files.

    Each file is read once here and once by lerobot's writer, which rewrites it whole: what is written here
    in between is a plain table, and the writer's episode records come from the table in memory.
    """
    from lerobot.annotations.steerable_pipeline.staging import EpisodeStaging
    from lerobot.annotations.steerable_pipeline.writer import LanguageColumnsWriter
    from lerobot.datasets.io_utils import load_tasks

    tasks = {int(i): str(t) for t, i in load_tasks(root)["task_index"].items()}
    tag_text = {e: json.dumps(p["tags"]) for e, p in preds.items()}  # once per episode, not per frame
    stage, records = Path(tempfile.mkdtemp(prefix="robodesc-annotate-")), []
    try:
        for path in sorted((root / "data").rglob("*.parquet")):
            table = pq.read_table(path)
            eps = table.column("episode_index").to_numpy()
            # episode -> (first row, rows): the files hold each episode's rows together, in order
            firsts, starts, counts = np.unique(eps, return_index=True, return_counts=True)
            per_row = eps.tolist()
            tags = pa.array([tag_text.get(e, "") for e in per_row], pa.string())
            conf = pa.array(
                [preds[e]["confidence"] if e in preds else float("nan") for e in per_row], pa.float32()
            )
            for name, col in ((PREDICTED_TAGS, tags), (PREDICTED_CONFIDENCE, conf)):
                i = table.schema.get_field_index(name)
                table = table.set_column(i, name, col) if i >= 0 else table.append_column(name, col)
            if task_index:
                old = table.column("task_index").to_numpy()
                new = np.array([task_index.get(int(e), t) for e, t in zip(eps, old, strict=True)])
                i = table.schema.get_field_index("task_index")
                table = table.set_column(i, "task_index", pa.array(new, table.schema.field(i).type))
            for e, s, n in zip(firsts.tolist(), starts.tolist(), counts.tolist(), strict=True):
                persistent, events = _staged_rows(table, s, n, preds.get(e))
                staging = EpisodeStaging(stage, e)
                staging.write("plan", persistent)
                if events:  # a missing file reads as no rows
                    staging.write("vqa", events)
                records.append(_record(table, path, s, n, tasks))
            tmp = path.with_suffix(path.suffix + ".tmp")
            pq.write_table(table, tmp)
            tmp.replace(path)
        LanguageColumnsWriter(drop_existing_subtask_index=False).write_all(records, stage, root)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def apply(root: Path, preds: dict[int, dict], provenance: dict) -> None:
    """Writes ``preds`` (episode -> prediction line) into the dataset copy at ``root`` (module docstring)."""
    from lerobot.datasets.io_utils import load_info, write_info
    from lerobot.datasets.language import language_feature_info

    task_index = _set_tasks(root, preds)
    _write_frames(root, preds, task_index)
    info = load_info(root)
    info.features = {
        **info.features,
        **language_feature_info(),
        PREDICTED_TAGS: {"dtype": "string", "shape": (1,), "names": None},
        PREDICTED_CONFIDENCE: {"dtype": "float32", "shape": (1,), "names": None},
    }
    from lerobot.datasets.io_utils import load_tasks

    info.total_tasks = len(load_tasks(root))
    (root / "meta" / "info.json").unlink()  # a copy, but never write through a link
    write_info(info, root)
    journal = root / "meta" / JOURNAL_FILE
    journal.unlink(missing_ok=True)
    append_journal(journal, (preds[e] for e in sorted(preds)))
    (root / "meta" / ANNOTATION_FILE).write_text(json.dumps(provenance, indent=2) + "\n", encoding="utf-8")
