"""Record scripted bimanual episodes into a LeRobotDataset.

    python -m dataset_builder.record --tasks pick,exchange --episodes 20 --root data/robodesc --seed 0
    python -m dataset_builder.record --condition=lighting --split=test --episodes 100 --root data/lighting

A generalization condition (`--condition`, `dataset_builder.conditions`) is its own dataset; its
perturbation of each episode is drawn from `default_rng([seed, 1])`, so provenance (the condition and
the seed) regenerates it.

Data flow:

    slot k (0..N-1) --> task = tasks[k % len(tasks)], seed = split offset + base seed + k
        --> run_episode (world reset, objects placed, expert driven at 20 Hz, success read from the sim)
        --> failed? retry the slot with seed + seeding.ATTEMPT_STRIDE (reported, never written as a success)
        --> add_frame x T (state, action, front image, tags, captions, seed) --> save_episode
    --> finalize --> language rows (paraphrases, steps, grounded VQA) --> meta/robodesc.json

Loading it back: `LeRobotDataset("local/robodesc", root="data/robodesc")` (no network needed).
Add `--push_to_hub your-name/robodesc` to upload the finished dataset (`dataset_builder.push`); the default
never uploads.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, fields
from pathlib import Path

import draccus
import numpy as np
from tqdm import tqdm

from dataset_builder import features as F
from dataset_builder import seeding
from dataset_builder.conditions import CONDITIONS, check_condition, condition_choices, condition_tasks
from dataset_builder.language import generate
from dataset_builder.language.schema import Color, GraspObject, Task
from dataset_builder.push import PushError, check_push_target, push_dataset
from dataset_builder.tasks import TASKS, Choices

logger = logging.getLogger(__name__)

CONTROL_HZ = 20


class RecordError(ValueError):
    """Bad recorder input; the message names the input and the valid choices."""


class RecordMismatchError(RecordError):
    """The root holds data recorded with other settings or physics: never to be added to or replaced."""


# Datasets whose provenance names no integrator were stepped by robosuite's, before the switch to Euler.
LEGACY_INTEGRATOR = "implicitfast"


def integrator_of(prov: dict) -> str:
    """The MuJoCo integrator that stepped the episodes of a dataset with provenance `prov`."""
    return prov.get("scene", {}).get("integrator", LEGACY_INTEGRATOR)


@dataclass
class RecordConfig:
    """Configuration of `python -m dataset_builder.record` (each field is documented by the comment above it).

    Slot k of a recording gets task `tasks[k % len(tasks)]` and seed `split offset + seed + k`, the split
    offset being that of the split under the condition (`dataset_builder.seeding`: disjoint blocks).
    """

    # Comma-separated tasks, e.g. "pick,exchange"; "all" = every implemented task
    tasks: str = "all"
    # Total number of episodes
    episodes: int = 10
    # Dataset folder (default: $HF_LEROBOT_HOME/<repo_id>)
    root: str | None = None
    # Dataset repository id
    repo_id: str = "local/robodesc"
    # Base seed: slot k records seed (split offset + seed + k)
    seed: int = 0
    # Seed range: train, val or test (disjoint blocks, and others per generalization condition)
    split: str = "train"
    # Front camera image side (pixels)
    camera_size: int = 128
    # Dataset fps, a divisor of the 20 Hz control rate. 5: every 4th control step is recorded (and
    # rendered); the captioner reads the first and last frame and a 64-step resampled trace, and half the
    # frames of 10 fps made an episode about a third cheaper.
    fps: int = 5
    # Pour: the particles ride with the container from the settle to the tilt (their contacts at rest
    # were most of a pour's physics); false simulates their contacts throughout (slower)
    carry_particles: bool = True
    # Generalization condition: standard (the cogent-action pairs held out), cogent_action, lighting,
    # object_variation or motion_variation (thesis Table 4.3)
    condition: str = "standard"
    # Comma-separated graspable objects allowed ("all")
    objects: str = "all"
    # Comma-separated colors allowed ("all")
    colors: str = "all"
    # Tries per episode slot before it is skipped
    max_attempts: int = 5
    # First episode slot (shards of a larger recording start later)
    first_slot: int = 0
    # Parallel recording processes; > 1 records seed-range shards with datatrove, then merges them
    workers: int = 1
    # Episodes per shard when sharded
    shard_size: int = 25
    # SLURM partition to launch the shards on (default: run locally)
    slurm_partition: str | None = None
    # SLURM time limit per shard job
    slurm_time: str = "04:00:00"

    def __post_init__(self):
        if self.episodes <= 0:
            raise RecordError(f"--episodes must be a positive number of episodes; got {self.episodes}")
        if self.split not in seeding.SPLITS:
            raise RecordError(f"--split must be one of {list(seeding.SPLITS)}; got {self.split!r}")
        # (no percent signs in this class body: draccus puts trailing source into argparse help strings)
        if self.fps <= 0 or divmod(CONTROL_HZ, self.fps)[1]:
            valid = [f for f in range(1, CONTROL_HZ + 1) if not divmod(CONTROL_HZ, f)[1]]
            raise RecordError(
                f"--fps must divide the {CONTROL_HZ} Hz control rate, one of {valid}; got {self.fps}"
            )
        if not 32 <= self.camera_size <= 1024:
            raise RecordError(f"--camera_size must be between 32 and 1024 pixels; got {self.camera_size}")
        if not 0 < self.max_attempts <= seeding.MAX_ATTEMPTS:
            raise RecordError(
                f"--max_attempts must be in [1, {seeding.MAX_ATTEMPTS}]; got {self.max_attempts}"
            )
        if self.first_slot < 0:
            raise RecordError(f"--first_slot must be >= 0; got {self.first_slot}")
        if self.workers <= 0 or self.shard_size <= 0:
            raise RecordError(
                f"--workers and --shard_size must be positive; got {self.workers}, {self.shard_size}"
            )
        if self.seed < 0 or self.seed + self.first_slot + self.episodes > seeding.ATTEMPT_STRIDE:
            raise RecordError(
                f"--seed must be in [0, {seeding.ATTEMPT_STRIDE - self.episodes}]; got {self.seed}"
            )
        try:
            check_condition(self.condition)
        except ValueError:
            raise RecordError(
                f"--condition must be one of {list(CONDITIONS)}; got {self.condition!r}"
            ) from None
        self.task_list()
        self.choices()

    def task_list(self) -> list[Task]:
        """The tasks to record, validated against the implemented ones."""
        implemented = [t.value for t in TASKS]
        names = (
            implemented if self.tasks == "all" else [t.strip() for t in self.tasks.split(",") if t.strip()]
        )
        bad = [n for n in names if n not in implemented]
        if bad or not names:
            known = [t.value for t in Task]
            raise RecordError(
                f"unknown or unimplemented task(s) {bad or [self.tasks]} in --tasks; "
                f"implemented: {implemented}"
                f" (of the thesis' {known})"
            )
        try:
            return condition_tasks(self.condition, [Task(n) for n in dict.fromkeys(names)])
        except ValueError as e:
            raise RecordError(f"--condition/--tasks: {e}") from None

    def choices(self) -> Choices:
        """The allowed objects and colors, under the recording condition."""
        choices = Choices(
            objects=_parse_enum(self.objects, GraspObject, "--objects"),
            colors=_parse_enum(self.colors, Color, "--colors"),
        )
        try:
            choices = condition_choices(self.condition, choices)
            for task in self.task_list():
                choices.for_task(task)
        except ValueError as e:
            raise RecordError(f"--condition/--objects: {e}") from None
        return choices

    def dataset_root(self) -> Path:
        """The dataset folder."""
        if self.root is not None:
            return Path(self.root)
        from lerobot.utils.constants import HF_LEROBOT_HOME

        return HF_LEROBOT_HOME / self.repo_id

    def slots(self) -> range:
        """The episode slots of this recording."""
        return range(self.first_slot, self.first_slot + self.episodes)

    def slot_seed(self, slot: int, attempt: int = 0) -> int:
        """The seed of try `attempt` of episode slot `slot`."""
        return seeding.episode_seed(self.split, self.condition, self.seed, slot, attempt)


@dataclass
class RecordCLIConfig(RecordConfig):
    """`python -m dataset_builder.record` options: a RecordConfig plus what to do once it is recorded.

    Attributes:
        push_to_hub: Hub dataset repo (`namespace/name`) to upload the finished dataset to (None: never).
    """

    # Upload the finished dataset to this Hub dataset repo, e.g. "your-name/robodesc" (default: never)
    push_to_hub: str | None = None

    def recording(self) -> RecordConfig:
        """The RecordConfig part: what provenance records (uploading is not part of how the data was made)."""
        return RecordConfig(**{f.name: getattr(self, f.name) for f in fields(RecordConfig)})


def underscore_flags(argv: list[str]) -> list[str]:
    """`--camera-size=64` -> `--camera_size=64`: the dashed spelling of our flags, as well as draccus' own."""
    out = []
    for arg in argv:
        if arg.startswith("--"):
            name, sep, value = arg[2:].partition("=")
            arg = "--" + name.replace("-", "_") + sep + value
        out.append(arg)
    return out


def parse_config(cls, argv: list[str] | None):
    """Draccus parsing that surfaces our own validation errors instead of draccus' generic wrapper."""
    argv = underscore_flags(sys.argv[1:] if argv is None else list(argv))
    try:
        return draccus.parse(cls, args=argv)
    except draccus.utils.ParsingError as e:
        cause = e.__cause__
        while cause is not None and not isinstance(cause, RecordError):
            cause = cause.__cause__
        if cause is not None:
            raise cause from None
        raise RecordError(str(e)) from None


def _parse_enum(text: str, enum, flag: str) -> tuple:
    if text == "all":
        return tuple(enum)
    names = [t.strip() for t in text.split(",") if t.strip()]
    valid = [e.value for e in enum]
    bad = [n for n in names if n not in valid]
    if bad or not names:
        raise RecordError(f"unknown value(s) {bad or [text]} in {flag}; valid: {valid}")
    return tuple(enum(n) for n in names)


@dataclass
class RecordSummary:
    """What a recording run did."""

    root: Path
    recorded: Counter = field(default_factory=Counter)
    attempts: Counter = field(default_factory=Counter)
    failures: list[dict] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    wall_s: float = 0.0
    resumed_from: int = 0
    # Episodes recorded by this run where `recorded` also counts earlier runs' (a resumed sharded run).
    this_run: int | None = None
    timings: Counter = field(default_factory=Counter)  # seconds: sim, render, write (encode + parquet)

    def success_rate(self, task: Task) -> float:
        """Successful episodes / attempts of a task."""
        return self.recorded[task] / self.attempts[task] if self.attempts[task] else float("nan")

    def report(self) -> str:
        """A human-readable summary."""
        lines = [f"dataset: {self.root}"]
        for task in sorted(self.attempts, key=lambda t: t.value):
            lines.append(
                f"  {task.value:9s} episodes={self.recorded[task]:5d} attempts={self.attempts[task]:5d} "
                f"success_rate={self.success_rate(task):.3f}"
            )
        n = sum(self.recorded.values())
        lines.append(f"  failures retried: {len(self.failures)}, slots skipped: {len(self.skipped)}")
        new = n if self.this_run is None else self.this_run  # not the shards recorded by an earlier run
        rate = new / self.wall_s * 3600 if self.wall_s else 0.0
        lines.append(f"  this run: {new} episodes, wall time {self.wall_s:.1f} s, {rate:.0f} episodes/hour")
        return "\n".join(lines)


# ----------------------------------------------------------------------------------------- dataset I/O
def open_dataset(cfg: RecordConfig):
    """Creates the dataset, or resumes a robodesc dataset recorded with the same settings.

    Returns:
        (dataset, number of episodes already there).

    Raises:
        RecordError: The root exists but is not a robodesc dataset, or was recorded with other settings.
    """
    from lerobot.datasets import LeRobotDataset

    root = cfg.dataset_root()
    prov_path = root / "meta" / F.PROVENANCE_FILE
    if root.exists() and any(root.iterdir()):
        if not prov_path.is_file() or not (root / "meta" / "info.json").is_file():
            raise RecordError(
                f"--root {root} exists and is not a robodesc dataset (no meta/{F.PROVENANCE_FILE}); "
                "choose an empty or new folder. Nothing was changed."
            )
        prov = json.loads(prov_path.read_text())
        check_same_physics(root, prov)
        encoder = video_encoder_of(root)
        mine, theirs = _comparable(cfg), _comparable_dict(prov.get("record_config", {}))
        if mine != theirs:
            diff = {k: (theirs.get(k), v) for k, v in mine.items() if theirs.get(k) != v}
            raise RecordMismatchError(
                f"--root {root} holds a dataset recorded with other settings {diff} (theirs, yours); "
                "use another --root. Nothing was changed."
            )
        try:
            ds = LeRobotDataset.resume(
                cfg.repo_id, root=root, video_backend="pyav", rgb_encoder=encoder, encoder_threads=1
            )
        except Exception as e:  # e.g. parquet files without footers after a SIGKILL
            raise RecordError(
                f"--root {root} holds a dataset that cannot be resumed ({type(e).__name__}: {e}); it was "
                "probably killed mid-write. Move it aside; `--workers N` records crash-safe shards."
            ) from None
        return ds, int(prov.get("next_slot", cfg.first_slot + ds.meta.total_episodes))
    if root.exists():
        root.rmdir()  # an empty folder: LeRobotDataset.create wants to make it itself
    ds = LeRobotDataset.create(
        cfg.repo_id,
        fps=cfg.fps,
        features=F.features(cfg.camera_size),
        root=root,
        robot_type=F.ROBOT_TYPE,
        use_videos=True,
        rgb_encoder=F.encoder_for(None),
        encoder_threads=1,
        video_backend="pyav",
    )
    write_provenance(root, cfg, episodes_done=0, next_slot=cfg.first_slot)
    return ds, cfg.first_slot


def _comparable(cfg: RecordConfig) -> dict:
    return _comparable_dict(vars(cfg))


def _comparable_dict(d: dict) -> dict:
    keys = ("tasks", "seed", "split", "camera_size", "fps", "objects", "colors", "repo_id", "first_slot")
    # datasets recorded before conditions existed are standard ones; before particle carrying, simulated
    return {k: d.get(k) for k in keys} | {
        "condition": d.get("condition") or "standard",
        "carry_particles": d.get("carry_particles", False),
    }


def check_same_physics(root: Path, prov: dict) -> None:
    """Refuses to add to a dataset (or shard) of other physics: another integrator or task timestep.

    Raises:
        RecordMismatchError: The provenance `prov` of `root` names another integrator than `sim.INTEGRATOR`,
            or a task's timestep other than its `substeps` give.
    """
    from dataset_builder.world import sim

    theirs = integrator_of(prov)
    if theirs != sim.INTEGRATOR:
        raise RecordMismatchError(
            f"{root} holds episodes simulated with MuJoCo's {theirs!r} integrator; this recorder steps "
            f"{sim.INTEGRATOR!r}, so adding to it would mix two physics in one dataset. Use another "
            "--root. Nothing was changed."
        )
    mine = {t.value: round(sim.timestep_of(TASKS[t].substeps) * 1000, 4) for t in TASKS}
    theirs_ms = {k: round(v * 1000, 4) for k, v in prov.get("scene", {}).get("timestep", {}).items()}
    other = {k: (v, mine[k]) for k, v in theirs_ms.items() if k in mine and v != mine[k]}
    if other:
        raise RecordMismatchError(
            f"{root} holds episodes stepped at other physics timesteps (ms, theirs and this recorder's: "
            f"{other}), so adding to it would mix two physics in one dataset. Use another --root. "
            "Nothing was changed."
        )


def video_encoder_of(root: Path):
    """The encoder that continues the camera video of the dataset (or shard) at `root` in its own codec.

    Raises:
        RecordMismatchError: Its camera is in a codec this recorder does not write.
    """
    info = json.loads((root / "meta" / "info.json").read_text())
    try:
        return F.encoder_for(info)
    except (KeyError, ValueError) as e:
        raise RecordMismatchError(
            f"{root} cannot be added to: {e}. Use another --root. Nothing was changed."
        ) from None


def _pour_particles(cfg: RecordConfig) -> dict | None:
    """How Pour's particles were simulated (for the card), or None without Pour."""
    if Task.POUR not in cfg.task_list():
        return None
    from dataset_builder.tasks.pour import N_PARTICLES

    return {"n": N_PARTICLES, "carried_until_tilt": cfg.carry_particles}


def write_provenance(root: Path, cfg: RecordConfig, episodes_done: int, next_slot: int) -> None:
    """meta/robodesc.json: enough to regenerate any episode from its seed (robomimic-style env meta)."""
    import importlib.metadata as md

    from dataset_builder import conditions as C
    from dataset_builder.tasks.base import JITTER, LOCATION_XY
    from dataset_builder.world import sim

    def version(pkg: str) -> str:
        try:
            return md.version(pkg)
        except md.PackageNotFoundError:
            return "unknown"

    prov = {
        "format": "robodesc/1",
        "versions": {p: version(p) for p in ("robodesc", "robosuite", "mujoco", "lerobot", "numpy")},
        "record_config": vars(cfg) | {"tasks_resolved": [t.value for t in cfg.task_list()]},
        "seeding": seeding.describe() | {"split_offset": seeding.split_offset(cfg.split, cfg.condition)},
        "scene": {
            "control_hz": CONTROL_HZ,
            "timestep": {t.value: sim.timestep_of(TASKS[t].substeps) for t in cfg.task_list()},
            "integrator": sim.INTEGRATOR,
            "record_every": CONTROL_HZ // cfg.fps,
            "locations_xy": {k.value: v for k, v in LOCATION_XY.items()},
            "location_jitter": JITTER,
            "pour_particles": _pour_particles(cfg),
        },
        "condition": C.describe(cfg.condition, cfg.split),
        "episodes_done": episodes_done,
        "next_slot": next_slot,
        "python": sys.version.split()[0],
    }
    path = root / "meta" / F.PROVENANCE_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(prov, indent=2))
    tmp.replace(path)


@contextlib.contextmanager
def keep_scheduling() -> Iterator[None]:
    """Restores this thread's scheduling policy after the block.

    lerobot encodes the videos with SVT-AV1 (libsvtav1), which switches the calling thread to SCHED_FIFO
    at priority 99 where it may (as root): a recorder then starves every other process of the machine
    (a training run beside it got ~10% of a core).
    """
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        yield
    finally:
        if (os.sched_getscheduler(0), os.sched_getparam(0)) != (policy, param):
            os.sched_setscheduler(0, policy, param)


def quiet_ffmpeg() -> None:
    """FFmpeg's native log at warnings: libx264 prints a dozen info lines per video file it closes.

    lerobot routes libav's log to Python only while it encodes and then restores FFmpeg's own callback,
    which prints at FFmpeg's level (info by default) what the encoder logs when it is freed afterwards.
    """
    import av.logging

    av.logging.set_libav_level(av.logging.WARNING)


@contextlib.contextmanager
def skip_noop_embedding() -> Iterator[None]:
    """Skips lerobot's image embedding of an episode's rows where no column holds images.

    `save_episode` runs `embed_images` on every episode: a per-row `datasets.map` of `embed_table_storage`,
    which rewrites only the columns whose features need their storage embedded (`datasets.Image` and the
    like). Our camera is a video, kept outside the parquet, so the map leaves the rows as they are, at ~4
    ms a frame: more than encoding the video (cProfile of 8 Pick episodes, 248 frames: 0.96 s against
    0.71 s). Inside the block `embed_images` runs only when
    `datasets.features.features.require_storage_embed` says a feature needs it; without that hook (another
    lerobot) the block changes nothing.
    """
    from datasets.features.features import require_storage_embed
    from lerobot.datasets import dataset_writer

    original = getattr(dataset_writer, "embed_images", None)
    if original is None:
        yield
        return

    def embed_images(dataset):
        return original(dataset) if require_storage_embed(dataset.features) else dataset

    dataset_writer.embed_images = embed_images
    try:
        yield
    finally:
        dataset_writer.embed_images = original


def write_episode(ds, ep, captions) -> None:
    """Appends one successful episode to the dataset."""
    from dataset_builder.memory_frames import frames_in_memory
    from dataset_builder.pixel_stats import count_pixel_stats

    tags = json.dumps(ep.tags, sort_keys=True)
    caps = json.dumps(captions.paraphrases)
    seed = np.array([ep.seed], dtype=np.int64)
    # A resumed dataset already declares lerobot's language columns; they are filled after finalize()
    # (lerobot drops values given at record time), so frames carry None for them.
    language = {k: None for k in ds.features if ds.features[k]["dtype"] == "language"}
    with frames_in_memory():  # the frames reach the encoder without a PNG round trip
        for t in range(len(ep.states)):
            ds.add_frame(
                {
                    **language,
                    F.OBS_STATE: ep.states[t],
                    F.ACTION: ep.actions[t],
                    F.OBS_IMAGE: ep.frames[t],
                    F.TAGS: tags,
                    F.CAPTIONS: caps,
                    F.SEED: seed,
                    F.TASK: captions.canonical,
                }
            )
        with keep_scheduling(), skip_noop_embedding(), count_pixel_stats():
            ds.save_episode(parallel_encoding=False)


# ----------------------------------------------------------------------------------------- main loop
@contextlib.contextmanager
def root_lock(root: Path, wait: bool = False) -> Iterator[None]:
    """Holds an exclusive lock on `root` (the file `<root>.lock` beside it) while one recorder writes it.

    Args:
        root: The dataset root.
        wait: Block until the lock is free (a shard whose previous, orphaned writer is finishing its
            episode); False: fail at once.

    Raises:
        RecordError: Another process holds the lock and `wait` is False.
    """
    lock = root.with_name(root.name + ".lock")
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "w") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            raise RecordError(
                f"another recorder is writing {root} (it holds {lock}); let it finish or stop it first"
            ) from None
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def record(
    cfg: RecordConfig,
    progress: bool = True,
    worlds=None,
    stop: Callable[[], bool] | None = None,
    wait_for_lock: bool = False,
) -> RecordSummary:
    """Records `cfg.episodes` episodes (continuing a partial dataset at the same root).

    Args:
        cfg: What to record.
        progress: Show a progress bar.
        worlds: A `WorldPool` to run the episodes in, kept open afterwards (a worker that records shard
            after shard reuses its compiled worlds and renderers); None: a pool of its own, closed at the end.
        stop: Asked before every slot; True ends the recording there, the dataset finalized and
            resumable (a shard worker whose parent recorder was killed).
        wait_for_lock: Wait for another recorder of the same root to finish instead of failing.

    Raises:
        RecordError: Bad settings, an existing dataset recorded with other settings, or another
            recorder writing the same root.
    """
    with root_lock(cfg.dataset_root(), wait=wait_for_lock):
        return _record(cfg, progress, worlds, stop)


def _record(cfg: RecordConfig, progress: bool, worlds, stop: Callable[[], bool] | None) -> RecordSummary:
    import datasets

    from cards.dataset_card import write_dataset_card
    from dataset_builder.episode import WorldPool, run_episode
    from dataset_builder.language_rows import append_language, episode_language, write_language_rows

    datasets.disable_progress_bars()  # lerobot's per-episode `Map` bars would bury ours
    quiet_ffmpeg()
    tasks, choices = cfg.task_list(), cfg.choices()
    ds, next_slot = open_dataset(cfg)
    end = cfg.slots().stop
    summary = RecordSummary(root=cfg.dataset_root(), resumed_from=next_slot - cfg.first_slot)
    if next_slot >= end:
        logger.info("%s already holds slots up to %d: nothing to do", summary.root, end)
        ds.finalize()
        return summary
    own_worlds = worlds is None
    if own_worlds:
        worlds = WorldPool(camera_size=cfg.camera_size, carry_particles=cfg.carry_particles)
    every = CONTROL_HZ // cfg.fps
    t0 = time.perf_counter()
    bar = tqdm(
        total=cfg.episodes,
        initial=next_slot - cfg.first_slot,
        desc="recording",
        unit="ep",
        disable=not progress,
    )
    try:
        for slot in range(next_slot, end):
            if stop is not None and stop():
                logger.warning("recording of %s stopped at slot %d (resumable)", summary.root, slot)
                break
            task = tasks[slot % len(tasks)]  # the global slot decides: shards record the same episodes
            for attempt in range(cfg.max_attempts):
                seed = cfg.slot_seed(slot, attempt)
                world = worlds.for_episode(task, seed, cfg.condition)
                ep = run_episode(world, task, seed, choices, record_every=every, condition=cfg.condition)
                summary.attempts[task] += 1
                if ep.success:
                    break
                summary.failures.append({"slot": slot, "task": task.value, "seed": seed, "reason": ep.reason})
                logger.warning("slot %d %s seed %d failed: %s", slot, task.value, seed, ep.reason)
            else:
                summary.skipped.append(slot)
                next_slot = slot + 1
                continue
            t_write = time.perf_counter()
            # the episode's language is on record before the episode itself (dataset_builder.language_rows)
            append_language(summary.root, episode_language(world, ep, cfg.fps))
            write_episode(ds, ep, generate(ep.tags, seed=ep.seed))
            summary.timings["write_s"] += time.perf_counter() - t_write
            summary.timings["sim_s"] += ep.timings["sim_s"]
            summary.timings["render_s"] += ep.timings["render_s"]
            next_slot = slot + 1
            summary.recorded[task] += 1
            bar.update(1)
            rates = {t.value[:4]: f"{summary.success_rate(t):.2f}" for t in summary.attempts}
            bar.set_postfix(success=rates)
    finally:
        bar.close()
        # The slots done are on record before the files are closed: killed in between, the dataset is
        # unreadable (moved aside and re-recorded, or refused) rather than readable with a stale next slot,
        # whose rerun recorded the last episode a second time.
        write_provenance(summary.root, cfg, episodes_done=ds.meta.total_episodes, next_slot=next_slot)
        ds.finalize()
        if own_worlds:
            worlds.close()
    write_language_rows(summary.root)
    write_dataset_card(summary.root)
    summary.wall_s = time.perf_counter() - t0
    return summary


def main(argv: list[str] | None = None) -> int:
    """CLI entry point: records, prints the summary and how to load the dataset."""
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        cli = parse_config(RecordCLIConfig, argv)
        cfg = cli.recording()
        if cli.push_to_hub is not None:
            check_push_target(cli.push_to_hub)  # before hours of recording, not after
        if cfg.workers > 1 or cfg.slurm_partition:
            from dataset_builder.distributed import record_sharded, shard_summary, shards_done

            t0, before = time.perf_counter(), shards_done(cfg)[0]
            root = record_sharded(cfg, local=cfg.slurm_partition is None)
            if root is None:
                print("shards launched on SLURM; rerun this command when they are done to merge")  # noqa: T201
                if cli.push_to_hub is not None:
                    print("--push_to_hub: nothing uploaded yet; the rerun that merges uploads")  # noqa: T201
                return 0
            summary = shard_summary(cfg, root, wall_s=time.perf_counter() - t0)
            summary.this_run = sum(summary.recorded.values()) - before
        else:
            summary = record(cfg)
    except PushError as e:
        print(f"error: --push_to_hub: {e}; nothing was recorded", file=sys.stderr)  # noqa: T201
        return 2
    except RecordError as e:
        print(f"error: {e}", file=sys.stderr)  # noqa: T201
        return 2
    print(summary.report())  # noqa: T201
    print(  # noqa: T201
        f"load it with:\n  from lerobot.datasets import LeRobotDataset\n"
        f"  ds = LeRobotDataset({cfg.repo_id!r}, root={str(summary.root)!r})"
    )
    if cli.push_to_hub is not None:
        return push_recording(summary.root, cli.push_to_hub)
    return 0


# ----------------------------------------------------------------------------------------- --push_to_hub
def push_recording(root: Path, repo_id: str) -> int:
    """Uploads a finished recording (`dataset_builder.push`); a failed upload keeps the recording.

    Returns:
        The exit code: 0 uploaded, 3 recorded but not uploaded (the message says how to retry).
    """
    try:
        url = push_dataset(root, repo_id)
    except PushError as e:
        print(  # noqa: T201
            f"error: {e}\nThe recording at {root} is complete and kept. Upload it later with:\n"
            f"  python -m dataset_builder.push {root} --repo-id {repo_id}",
            file=sys.stderr,
        )
        return 3
    print(f"uploaded to {url}")  # noqa: T201
    return 0


if __name__ == "__main__":
    sys.exit(main())
