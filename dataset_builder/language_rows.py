"""Writes each episode's language into lerobot's native `language_persistent` / `language_events` columns.

LeRobot 0.6.1 has no API to write language rows at record time (its recorder drops values given to
`add_frame`); its annotation pipeline writes them after `finalize()`. We drive that pipeline's staging
and writer (`EpisodeStaging`, `LanguageColumnsWriter`) without a VLM, with the rows the simulator knows:

- persistent: the paraphrases as `task_aug` rows (from the dataset's own `annotation.captions`, which
  lerobot's recipe renderer rotates through as `${task}`); a `plan` at t=0 listing the expert's steps; a
  `subtask` row at each step's first frame; a `memory` row (what has been done) at each step change; a
  `motion` row per step (each arm's grip-site motion in the robot frame, wrist turn, gripper);
- events: grounded `vqa` question/answer pairs (`dataset_builder.grounding`).

Everything but the paraphrases is made while the episode's world is at hand (`episode_language`) and
kept, one JSON line per episode keyed by its seed, in `meta/robodesc_language.jsonl` (`SIDECAR`): it
survives a resumed recording, and the shard merge concatenates the shards' files (`merge_sidecars`),
since episode indices change there and seeds do not. The line is appended before the episode is saved,
so a recorder killed in between re-records the slot with the same seed and the same line.
`write_language_rows` then (re)writes every episode's rows; it can be rerun at any time.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from dataset_builder import features as F
from dataset_builder.grounding import frame_time, vqa_rows
from dataset_builder.language.schema import is_failure
from dataset_builder.language.step_sentences import plan_text, render_steps

SIDECAR = "robodesc_language.jsonl"
MOVE_MIN = 0.02  # m: smaller grip-site displacements along an axis are not named in motion rows
TURN_MIN = np.deg2rad(20.0)  # smaller wrist turns are not named
GRIP_MIN = 0.25  # smaller changes of the gripper opening (0 closed .. 1 open) are not named
# Robot-frame axes: both bases face +x (the table's front), +y is the robots' left.
AXES = (("forward", "back"), ("left", "right"), ("up", "down"))
ARMS = (("left", 0), ("right", 7))  # state offset of each arm (6 joints + gripper opening)


def _row(style: str, content: str, t: float) -> dict:
    return {
        "role": "assistant",
        "content": content,
        "style": style,
        "timestamp": t,
        "camera": None,
        "tool_calls": None,
    }


def motion_text(states: np.ndarray, sites: np.ndarray, a: int, b: int) -> str:
    """Each arm's primitives from state `a` to `b`, in the robot frame ("The left arm moves down 12 cm").

    Args:
        states: (N, 14) states (the steps' start states, then the episode's last).
        sites: (N, 2, 3) their grip-site positions (`SceneGeometry.grip_poses`), left arm first.
        a: The step's start state.
        b: The next step's start state (the episode's last state for the last step).
    """
    clauses = []
    for arm, (side, off) in enumerate(ARMS):
        d = sites[b, arm] - sites[a, arm]
        moves = sorted(
            ((abs(v), words[v < 0]) for v, words in zip(d, AXES, strict=True) if abs(v) >= MOVE_MIN),
            reverse=True,
        )
        parts = []
        if moves:
            parts.append("moves " + " and ".join(f"{w} {round(m * 100)} cm" for m, w in moves[:2]))
        turn = float(states[b, off + 5] - states[a, off + 5])
        if abs(turn) >= TURN_MIN:
            parts.append(f"turns its wrist {round(np.rad2deg(abs(turn)))} degrees")
        grip = float(states[b, off + 6] - states[a, off + 6])
        if abs(grip) >= GRIP_MIN:
            parts.append("closes its gripper" if grip < 0 else "opens its gripper")
        if parts:
            clauses.append(f"the {side} arm " + ", ".join(parts))
    if not clauses:
        return "Both arms hold still."
    text = "; ".join(clauses) + "."
    return text[0].upper() + text[1:]


def episode_language(world, ep, fps: int) -> dict:
    """The language of one episode, as the JSON line `SIDECAR` keeps.

    A failed episode gets its motion rows and grounded answers (what the simulator measured) but no
    plan, subtask or memory rows: those would say that each of the expert's steps was done.

    Args:
        world: The world the episode ran in (still at hand: grounded answers render from it).
        ep: The `Episode` (`run_episode` with its steps and per-frame simulator positions).
        fps: The dataset's frame rate.

    Returns:
        `{"seed", "persistent": [staged rows], "events": [staged rows], "centres": {frame: {label: xyz}}}`.
    """
    steps = ep.step_frames()
    frames = [(frame, step) for frame, step, _ in steps]
    sentences = None if is_failure(ep.tags) else render_steps(ep.tags, [step for _, step in frames], ep.seed)
    # motion between the exact control steps where the steps start (the frames round them up)
    starts = np.asarray([state for _, _, state in steps] + [ep.states[-1]])
    sites, _ = world.geometry.grip_poses(starts)
    failed = is_failure(ep.tags)
    persistent = [] if failed else [_row("plan", plan_text(sentences.subtasks), 0.0)]
    for k, (frame, _) in enumerate(frames):
        t = frame_time(frame, fps)
        if not failed:
            persistent.append(_row("subtask", sentences.subtasks[k], t))
        persistent.append(_row("motion", motion_text(starts, sites, k, k + 1), t))
        if k and not failed:
            persistent.append(_row("memory", sentences.memory(k), t))
    events, centres = vqa_rows(world, ep, frames, fps)
    return {"seed": int(ep.seed), "persistent": persistent, "events": events, "centres": centres}


def append_language(root: str | Path, line: dict, name: str = SIDECAR) -> None:
    """Appends an episode's line to the dataset's `SIDECAR` (before the episode itself is saved).

    `name`: another per-seed file of meta/ (`dataset_builder.rollout.OUTCOME_LINES`).
    """
    path = Path(root) / "meta" / name
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a", encoding="utf-8") as f:
        f.write(json.dumps(line, separators=(",", ":")) + "\n")


def read_keyed_lines(path: Path, key: str) -> dict[int, dict]:
    """`line[key]` -> line of a JSON-lines file ({} without one); a line cut by a kill is skipped."""
    out: dict[int, dict] = {}
    if not path.is_file():
        return out
    for text in path.read_text(encoding="utf-8").splitlines():
        try:
            line = json.loads(text)
            out[int(line[key])] = line
        except (ValueError, KeyError, TypeError):
            continue
    return out


def read_language(root: str | Path) -> dict[int, dict]:
    """Seed -> the episode's line in `SIDECAR` ({} without one); a line cut by a kill is skipped."""
    return read_keyed_lines(Path(root) / "meta" / SIDECAR, "seed")


def merge_sidecars(shards: list[Path], root: Path, name: str = SIDECAR) -> None:
    """Concatenates the shards' `SIDECAR` files (or the per-seed file `name`) into the dataset at `root`."""
    path = Path(root) / "meta" / name
    with path.open("w", encoding="utf-8") as out:
        for shard in shards:
            for line in read_keyed_lines(Path(shard) / "meta" / name, "seed").values():
                out.write(json.dumps(line, separators=(",", ":")) + "\n")


def _episode_columns(root: Path) -> tuple[dict[int, list[str]], dict[int, int]]:
    """(episode -> its paraphrases, episode -> its seed), read from the data files."""
    captions: dict[int, list[str]] = {}
    seeds: dict[int, int] = {}
    for path in sorted((root / "data").rglob("*.parquet")):
        table = pq.read_table(path, columns=["episode_index", F.CAPTIONS, F.SEED])
        eps = table.column("episode_index").to_pylist()
        caps = table.column(F.CAPTIONS).to_pylist()
        seed = table.column(F.SEED).to_pylist()
        for e, c, s in zip(eps, caps, seed, strict=True):
            if e not in captions:
                captions[e] = json.loads(c)
                seeds[e] = int(s[0] if isinstance(s, list) else s)
    return captions, seeds


def task_aug_rows(captions: list[str]) -> list[dict]:
    """The paraphrases as lerobot's `task_aug` rows (role user, t=0)."""
    return [{**_row("task_aug", c, 0.0), "role": "user"} for c in captions]


def write_language_rows(root: str | Path) -> int:
    """Adds/refreshes every episode's language rows in a finalized dataset. Returns the episode count."""
    from lerobot.annotations.steerable_pipeline.reader import iter_episodes
    from lerobot.annotations.steerable_pipeline.staging import EpisodeStaging
    from lerobot.annotations.steerable_pipeline.writer import LanguageColumnsWriter
    from lerobot.datasets.io_utils import load_info, write_info
    from lerobot.datasets.language import language_feature_info

    root = Path(root)
    captions, seeds = _episode_columns(root)
    lines = read_language(root)
    records = list(iter_episodes(root))
    stage = Path(tempfile.mkdtemp(prefix="robodesc-lang-"))
    try:
        for rec in records:
            line = lines.get(seeds.get(rec.episode_index, -1), {})
            staging = EpisodeStaging(stage, rec.episode_index)
            staging.write(
                "plan", task_aug_rows(captions.get(rec.episode_index, [])) + line.get("persistent", [])
            )
            staging.write("vqa", line.get("events", []))
        LanguageColumnsWriter().write_all(records, stage, root)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    info = load_info(root)
    info.features = {**info.features, **language_feature_info()}
    write_info(info, root)
    return len(records)
