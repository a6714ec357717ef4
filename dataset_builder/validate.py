"""Check a robodesc dataset end to end.

    python -m dataset_builder.validate data/robodesc

Checks the schema and feature names, every episode's frame count, that video frames decode at each
episode's first and last timestamp, that tags are valid and agree with what the inverse template engine
reads from the canonical sentence and from every paraphrase, that seeds are unique, and the language
columns (`dataset_builder.language_check`: lerobot's own validator, subtask timing, the subtasks read
back to the tags, every bounding box inside the frame and on its object), and that the failure
episodes (`--failure_rate`) are the ones `meta/robodesc_outcomes.json` lists. A dataset recorded
without language (`--language false`, `dataset_builder.rollout`) has no tags, captions or language
rows to check: its tasks must read as whole success tag sets (intended instructions), and its outcome
lines and `meta/robodesc_outcomes.json` must be there and agree. Prints one line per
problem (with the episode index), then the failure episodes per task and phase, and exits 0 only if
everything passes; a folder that is not a
LeRobotDataset (or a corrupt one) gets a clear error, not a traceback.
"""

from __future__ import annotations

import json
import logging
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from dataset_builder import features as F
from dataset_builder.cli import cli_main
from dataset_builder.dataset_files import missing_files_message
from dataset_builder.language import parse
from dataset_builder.language.schema import validate_tags
from dataset_builder.language_check import check_language
from dataset_builder.outcomes import OUTCOMES_FILE, failure_counts, outcomes
from dataset_builder.rollout import is_rollout, read_instruction, rollout_outcomes
from dataset_builder.world.sim import STATE_NAMES

logger = logging.getLogger(__name__)


class DatasetError(ValueError):
    """The folder is not a (readable) robodesc dataset."""


@dataclass
class Report:
    """Problems found, by episode (-1 = dataset-level)."""

    root: Path
    episodes: int = 0
    problems: list[tuple[int, str]] = field(default_factory=list)
    failures: dict[str, dict[str, int]] = field(default_factory=dict)  # task -> {"phase/result": n}
    unlabeled: bool = False  # recorded with --language false (a policy rollout's dataset)

    @property
    def ok(self) -> bool:
        """True when no problem was found."""
        return not self.problems

    def add(self, episode: int, msg: str) -> None:
        """Records a problem of an episode (-1: the dataset as a whole)."""
        self.problems.append((episode, msg))

    def text(self) -> str:
        """One line per problem, then a verdict."""
        lines = [f"{'episode ' + str(e) if e >= 0 else 'dataset'}: {m}" for e, m in self.problems]
        for task, modes in self.failures.items():
            lines.append(f"failure episodes of {task}: " + ", ".join(f"{m} {n}" for m, n in modes.items()))
        verdict = "OK" if self.ok else f"{len(self.problems)} problem(s)"
        kind = " (unlabeled: recorded with --language false)" if self.unlabeled else ""
        return "\n".join([*lines, f"{self.root}: {self.episodes} episodes checked{kind}, {verdict}"])


def _open(root: Path, repo_id: str | None):
    if not root.is_dir():
        raise DatasetError(f"{root} is not a folder")
    info = root / "meta" / "info.json"
    if not info.is_file():
        raise DatasetError(f"{root} is not a LeRobotDataset (no meta/info.json)")
    try:
        meta = json.loads(info.read_text())
    except json.JSONDecodeError as e:
        raise DatasetError(f"{info} is not valid JSON ({e})") from None
    if meta.get("codebase_version") != "v3.0":
        raise DatasetError(f"{root}: LeRobotDataset format {meta.get('codebase_version')!r}, expected 'v3.0'")
    missing = missing_files_message(root)  # else lerobot turns to the Hub for them
    if missing is not None:
        raise DatasetError(missing)
    from lerobot.datasets import LeRobotDataset

    try:
        return LeRobotDataset(repo_id or "local/robodesc", root=root, video_backend="pyav")
    except Exception as e:  # lerobot raises many kinds on corrupt files; name the dataset and the cause
        raise DatasetError(f"{root} could not be loaded by LeRobotDataset: {type(e).__name__}: {e}") from None


def validate(root: str | Path, repo_id: str | None = None, decode_video: bool = True) -> Report:
    """Validates a dataset; see the module docstring for what is checked."""
    root = Path(root)
    ds = _open(root, repo_id)
    rollout = is_rollout(root)
    rep = Report(root=root, episodes=ds.meta.total_episodes, unlabeled=rollout)
    feats = ds.meta.features
    if not _check_schema(root, feats, rollout, rep):
        return rep
    labels = [] if rollout else [F.TAGS, F.CAPTIONS]
    table = ds.hf_dataset.select_columns(["episode_index", *labels, F.SEED, "task_index"]).data
    ep_col = table.column("episode_index").to_pylist()
    counts = Counter(ep_col)
    firsts: dict[int, int] = {}
    for i, e in enumerate(ep_col):
        firsts.setdefault(e, i)
    seeds: dict[int, int] = {}
    seed_of: dict[int, int] = {}  # episode -> its seed, where no other episode has it
    tags_of: dict[int, dict] = {}  # episode -> its tags (without language: its intended tags)
    task_of = {int(i): str(t) for t, i in zip(ds.meta.tasks.index, ds.meta.tasks["task_index"], strict=True)}
    for e in range(ds.meta.total_episodes):
        ep = ds.meta.episodes[e]
        length = int(ep["length"])
        if counts.get(e, 0) != length:
            rep.add(e, f"{counts.get(e, 0)} frames in data, meta says {length}")
        if e not in firsts:
            continue
        row = firsts[e]
        canonical = task_of.get(int(table.column("task_index")[row].as_py()))
        tags = (
            _check_instruction(e, canonical, rep) if rollout else _check_labels(e, table, row, canonical, rep)
        )
        if tags is None:
            continue
        seed = int(table.column(F.SEED)[row].as_py())
        if seed in seeds:
            rep.add(e, f"seed {seed} already used by episode {seeds[seed]}")
            seed_of.pop(seeds[seed], None)
        else:
            seed_of[e] = seed
        seeds[seed] = e
        tags_of[e] = tags
        if decode_video:
            _check_frames(ds, e, feats, rep)
    if rollout:
        _check_rollout_outcomes(root, tags_of, rep)
    else:
        check_language(root, tags_of, seed_of, int(feats[F.OBS_IMAGE]["shape"][0]), rep.add)
        _check_outcomes(root, tags_of, rep)
    return rep


def _check_schema(root: Path, feats: dict, rollout: bool, rep: Report) -> bool:
    """The features and the provenance file; False where the dataset is not a robodesc one at all."""
    missing = [k for k in (F.ROLLOUT_KEYS if rollout else F.REQUIRED_KEYS) if k not in feats]
    if missing:
        rep.add(-1, f"missing features {missing}; this is not a robodesc dataset (has {sorted(feats)})")
        return False
    if rollout and any(k in feats for k in (*F.LABELS, F.LANGUAGE_PERSISTENT, F.LANGUAGE_EVENTS)):
        rep.add(-1, "recorded with --language false, yet it holds tags, captions or language rows")
    for key in (F.OBS_STATE, F.ACTION):
        if list(feats[key]["names"]) != list(STATE_NAMES) or tuple(feats[key]["shape"]) != (14,):
            rep.add(
                -1, f"{key}: names/shape {feats[key]['names']} {feats[key]['shape']} differ from the schema"
            )
    if feats[F.OBS_IMAGE]["dtype"] != "video":
        rep.add(-1, f"{F.OBS_IMAGE} is stored as {feats[F.OBS_IMAGE]['dtype']!r}, expected video")
    if not (root / "meta" / F.PROVENANCE_FILE).is_file():
        rep.add(-1, f"meta/{F.PROVENANCE_FILE} (provenance) is missing")
    return True


def _check_labels(e: int, table, row: int, canonical: str | None, rep: Report) -> dict | None:
    """An episode's tags, read back from its canonical sentence and every paraphrase; None if unreadable."""
    try:
        tags = validate_tags(json.loads(table.column(F.TAGS)[row].as_py()))
        captions = json.loads(table.column(F.CAPTIONS)[row].as_py())
    except (ValueError, TypeError) as err:
        rep.add(e, f"bad tags or captions: {err}")
        return None
    for name, sentence in [
        ("canonical task", canonical),
        *[(f"caption {k}", c) for k, c in enumerate(captions)],
    ]:
        if sentence is None:
            rep.add(e, f"{name} missing")
        elif parse(sentence, task=tags["task"]) != tags:
            rep.add(e, f"{name} {sentence!r} reads as {parse(sentence, task=tags['task'])}, tags say {tags}")
    if len(captions) != 4:
        rep.add(e, f"{len(captions)} paraphrases, expected 4")
    return tags


def _check_instruction(e: int, sentence: str | None, rep: Report) -> dict | None:
    """Without language: the episode's task is an instruction, a whole success tag set; its tags."""
    try:
        return read_instruction(sentence)
    except ValueError as err:
        rep.add(e, f"task {sentence!r} is not an intended instruction: {err}")
        return None


def _check_frames(ds, e: int, feats: dict, rep: Report) -> None:
    """The episode's first and last video frames decode, at the camera's size."""
    ep = ds.meta.episodes[e]
    for idx in (int(ep["dataset_from_index"]), int(ep["dataset_to_index"]) - 1):
        try:
            img = ds[idx][F.OBS_IMAGE]
            if tuple(img.shape[-2:]) != tuple(feats[F.OBS_IMAGE]["shape"][:2]):
                rep.add(e, f"frame {idx} decodes to shape {tuple(img.shape)}")
        except Exception as err:  # noqa: BLE001 - any decoder failure is a problem to report
            rep.add(e, f"video frame {idx} does not decode: {type(err).__name__}: {err}")


def _check_outcomes(root: Path, tags_of: dict[int, dict], rep: Report, required: bool = False) -> None:
    """The failures per task and phase; `meta/OUTCOMES_FILE` lists exactly the failure episodes.

    `required`: the file must be there even without failures (a dataset without language).
    """
    rep.failures = failure_counts(tags_of)
    path = root / "meta" / OUTCOMES_FILE
    if not path.is_file():
        if rep.failures or required:
            why = "the data holds failure episodes" if rep.failures else "recorded with --language false"
            rep.add(-1, f"meta/{OUTCOMES_FILE} is missing; {why}")
        return
    try:
        listed = json.loads(path.read_text())
    except ValueError as e:
        rep.add(-1, f"meta/{OUTCOMES_FILE} is not valid JSON ({e})")
        return
    if listed != outcomes(tags_of):
        rep.add(-1, f"meta/{OUTCOMES_FILE} does not list the episodes whose tags say they failed")


def _check_rollout_outcomes(root: Path, intended_of: dict[int, dict], rep: Report) -> None:
    """Without language: every episode has its outcome line, of its task; `OUTCOMES_FILE` lists them."""
    try:
        lines = rollout_outcomes(root)
    except ValueError as e:
        rep.add(-1, str(e))
        return
    for e, tags in sorted(intended_of.items()):
        if lines[e]["task"] != tags["task"]:
            rep.add(
                e, f"the instruction is of task {tags['task']!r}, its outcome line of {lines[e]['task']!r}"
            )
    _check_outcomes(root, lines, rep, required=True)


@cli_main(DatasetError)
def main(argv: list[str] | None = None) -> int:
    """CLI: `python -m dataset_builder.validate ROOT [--repo-id ID] [--no-video]` (exit 1: problems found)."""
    import argparse

    p = argparse.ArgumentParser(
        prog="python -m dataset_builder.validate", description=__doc__.splitlines()[0]
    )
    p.add_argument("root")
    p.add_argument("--repo-id", default=None)
    p.add_argument("--no-video", action="store_true", help="skip decoding first/last frames")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    rep = validate(args.root, args.repo_id, decode_video=not args.no_video)
    print(rep.text())  # noqa: T201
    return 0 if rep.ok else 1


if __name__ == "__main__":
    sys.exit(main())
