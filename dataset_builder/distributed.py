"""Recording on several processes or a cluster: seed-range shards as a datatrove pipeline, then a merge.

    python -m dataset_builder.record --episodes 10000 --workers 2            # this machine
    python -m dataset_builder.record --episodes 10000 --slurm_partition cpu  # a SLURM cluster

Each datatrove task `rank` records the global episode slots [rank * shard_size, (rank + 1) * shard_size)
into its own LeRobotDataset under `<root>.shards/shard-<rank>`; slot k always gets task
`tasks[k % len(tasks)]` and seed `split offset + seed + k`, so the data is the same whatever the number
of workers. datatrove marks finished tasks as completed and skips them on a rerun; a shard interrupted
mid-way is resumed by the recorder, or, if it was killed so hard that its files are unreadable, moved
aside and re-recorded whole. When every shard is complete, lerobot's `aggregate_datasets` merges them
into `<root>` (as lerobot's own `examples/port_datasets/slurm_aggregate_shards.py` does), and the merged
dataset gets its provenance, language rows and card.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import os
import shutil
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

from datatrove.pipeline.base import PipelineStep

from dataset_builder import features as F
from dataset_builder.record_config import RecordConfig, RecordError, RecordMismatchError
from dataset_builder.root_guard import check_sharded, claim_root

logger = logging.getLogger(__name__)
SHARD_STATS = (
    "robodesc_shard_stats.json"  # per shard: episodes, attempts, failures, timings (summed over runs)
)
TERMINAL_LOG = "recorder.log"  # in the shards' log folder: what the workers wrote to stderr


def shard_dir(root: Path) -> Path:
    """Where the shards of the dataset at `root` are recorded."""
    return root.parent / f"{root.name}.shards"


def n_shards(episodes: int, shard_size: int) -> int:
    """Number of shards of a recording."""
    return math.ceil(episodes / shard_size)


def shard_configs(cfg: RecordConfig) -> list[RecordConfig]:
    """The RecordConfig of every shard of the sharded recording `cfg`."""
    step = RecordShard(dataclasses.asdict(cfg) | {"root": str(cfg.dataset_root())})
    return [step.shard_config(r) for r in range(n_shards(cfg.episodes, cfg.shard_size))]


class RecordShard(PipelineStep):
    """datatrove step: records the episode slots of one shard (`rank`)."""

    name = "record shard"
    type = "robodesc"

    def __init__(self, config: dict):
        super().__init__()
        self.config = config  # a RecordConfig as a plain dict (pickled to the workers)

    def shard_config(self, rank: int):
        """The RecordConfig of shard `rank`."""
        c = dict(self.config)
        size, total = c["shard_size"], c["episodes"]
        first = c["first_slot"] + rank * size
        root = shard_dir(Path(c["root"])) / f"shard-{rank:05d}"
        c.update(
            first_slot=first,
            episodes=min(size, c["first_slot"] + total - first),
            root=str(root),
            workers=1,
            slurm_partition=None,
            repo_id=f"{c['repo_id']}_shard{rank:05d}",
        )
        return RecordConfig(**c)

    def run(self, data=None, rank: int = 0, world_size: int = 1):
        """Records the shard (resuming it, or re-recording it when its files are unreadable)."""
        from dataset_builder.recorder import record

        cfg = self.shard_config(rank)
        worlds = worker_worlds(cfg.camera_size, cfg.carry_particles)
        # A worker outlives a killed parent recorder; it stops at its next episode (the shard stays
        # finalized and resumable) rather than write on beside the rerun, which waits for its lock.
        parent = os.getppid()
        kw = {
            "progress": False,
            "worlds": worlds,
            "stop": lambda: os.getppid() != parent,
            "wait_for_lock": True,
        }
        try:
            summary = record(cfg, **kw)
        except RecordMismatchError:  # other settings or physics: the user's call, never re-recorded
            raise
        except Exception as e:  # a shard killed mid-write: keep its files aside, record it again
            root = cfg.dataset_root()
            if not root.exists():
                raise
            aside = root.with_name(f"{root.name}.broken-{int(time.time())}")
            logger.warning(
                "shard %d unreadable (%s: %s); moved to %s and re-recorded", rank, type(e).__name__, e, aside
            )
            shutil.move(root, aside)
            summary = record(cfg, **kw)
        write_shard_stats(cfg.dataset_root(), summary)
        self.stat_update("episodes", value=sum(summary.recorded.values()))
        yield from ()


# This worker process's compiled worlds, kept from shard to shard (datatrove's local executor runs many
# shards per process): compiling the five task scenes and starting their renderers again for every shard
# of 25 episodes cost seconds per episode. Episodes only ever `reset()` a world, as in a one-process run.
_WORKER_WORLDS: dict[tuple[int, bool], object] = {}


def worker_worlds(camera_size: int, carry_particles: bool = True):
    """The `WorldPool` of this process for `camera_size` (and particle carrying), made on first use."""
    from dataset_builder.episode import WorldPool

    key = (camera_size, carry_particles)
    if key not in _WORKER_WORLDS:
        _WORKER_WORLDS[key] = WorldPool(camera_size=camera_size, carry_particles=carry_particles)
    return _WORKER_WORLDS[key]


# ------------------------------------------------------------------------------ progress and summary
def write_shard_stats(root: Path, summary) -> None:
    """Adds one run's counts to the shard's `SHARD_STATS` file (a resumed shard adds to what was there)."""
    path = root / "meta" / SHARD_STATS
    old = {}
    with contextlib.suppress(OSError, ValueError):  # none yet (or unreadable): this run's counts only
        old = json.loads(path.read_text())
    stats = {
        "recorded": dict(
            Counter(old.get("recorded", {})) + Counter({t.value: n for t, n in summary.recorded.items()})
        ),
        "attempts": dict(
            Counter(old.get("attempts", {})) + Counter({t.value: n for t, n in summary.attempts.items()})
        ),
        "failures": old.get("failures", []) + summary.failures,
        "failed": dict(Counter(old.get("failed", {})) + summary.failed),
        "skipped": old.get("skipped", []) + summary.skipped,
        "timings": dict(Counter(old.get("timings", {})) + Counter(summary.timings)),
    }
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(stats, indent=1))
    tmp.replace(path)  # atomic: a SIGKILL mid-write leaves the previous file, never half of one


def _shard_roots(cfg) -> list[Path]:
    return [
        shard_dir(cfg.dataset_root()) / f"shard-{r:05d}"
        for r in range(n_shards(cfg.episodes, cfg.shard_size))
    ]


def shards_done(cfg) -> tuple[int, int, int]:
    """(episodes written, successes, attempts) over the shards so far (rates from finished shards only)."""
    episodes = ok = tries = 0
    for root in _shard_roots(cfg):
        info, stats = root / "meta" / "info.json", root / "meta" / SHARD_STATS
        with contextlib.suppress(OSError, ValueError, KeyError):
            episodes += json.loads(info.read_text())["total_episodes"]
        with contextlib.suppress(OSError, ValueError):
            s = json.loads(stats.read_text())
            ok, tries = ok + sum(s["recorded"].values()), tries + sum(s["attempts"].values())
    return episodes, ok, tries


def watch_progress(cfg, stop: threading.Event, file: TextIO | None = None, every_s: float = 5.0) -> None:
    """A progress bar (episodes written, success rate, ETA) over the shards on `file`, until `stop` is set."""
    from tqdm import tqdm

    start, _, _ = shards_done(cfg)
    with tqdm(total=cfg.episodes, initial=start, desc="recording (shards)", unit="ep", file=file) as bar:
        while True:
            episodes, ok, tries = shards_done(cfg)
            bar.update(max(0, episodes - bar.n))
            if tries:
                bar.set_postfix(success=f"{ok / tries:.3f}")
            if stop.wait(every_s):
                break


def shard_summary(cfg, root: Path, wall_s: float):
    """The RecordSummary of a sharded recording, from the shards' stats files."""
    from dataset_builder.language.schema import Task
    from dataset_builder.recorder import RecordSummary

    summary = RecordSummary(root=root, wall_s=wall_s)
    for shard in _shard_roots(cfg):
        try:
            s = json.loads((shard / "meta" / SHARD_STATS).read_text())
        except (OSError, ValueError):  # a shard without stats (recorded before they existed)
            continue
        summary.recorded.update({Task(t): n for t, n in s["recorded"].items()})
        summary.attempts.update({Task(t): n for t, n in s["attempts"].items()})
        summary.failures += s["failures"]
        summary.failed.update(s.get("failed", {}))
        summary.skipped += s["skipped"]
        summary.timings.update(s["timings"])
    return summary


def make_executor(cfg, local: bool = True):
    """The datatrove executor of a sharded recording (LocalPipelineExecutor or SlurmPipelineExecutor)."""
    root = cfg.dataset_root()
    config = dataclasses.asdict(cfg) | {"root": str(root)}
    pipeline = [RecordShard(config)]
    tasks = n_shards(cfg.episodes, cfg.shard_size)
    logs = str(shard_dir(root) / "logs")
    if local:
        from datatrove.executor import LocalPipelineExecutor

        return LocalPipelineExecutor(
            pipeline, tasks=tasks, workers=cfg.workers, logging_dir=logs, start_method="spawn"
        )
    from datatrove.executor import SlurmPipelineExecutor

    return SlurmPipelineExecutor(
        pipeline,
        tasks=tasks,
        workers=cfg.workers if cfg.workers > 1 else -1,
        time=cfg.slurm_time,
        partition=cfg.slurm_partition,
        cpus_per_task=1,
        mem_per_cpu_gb=4,
        job_name="robodesc-record",
        logging_dir=logs,
        venv_path=str(Path(".venv/bin/activate").resolve()),
    )


def merge_shards(cfg) -> Path:
    """Aggregates the complete shards into `cfg.dataset_root()`; returns it."""
    from lerobot.datasets import aggregate_datasets

    from cards.dataset_card import write_dataset_card
    from dataset_builder.language_rows import merge_sidecars, write_language_rows
    from dataset_builder.outcomes import write_outcomes
    from dataset_builder.provenance import check_same_physics, write_provenance
    from dataset_builder.rollout import OUTCOME_LINES

    root = cfg.dataset_root()
    shards = shard_configs(cfg)
    codecs: dict[str, list[str]] = {}
    for s in shards:
        prov = json.loads((s.dataset_root() / "meta" / F.PROVENANCE_FILE).read_text())
        check_same_physics(s.dataset_root(), prov)  # a shard left by an older recorder
        if prov["next_slot"] < s.slots().stop:
            raise RecordError(
                f"shard {s.dataset_root()} is incomplete (next slot {prov['next_slot']}); rerun"
            )
        info = json.loads((s.dataset_root() / "meta" / "info.json").read_text())
        codecs.setdefault(F.camera_codec(info), []).append(s.dataset_root().name)
    if len(codecs) > 1:
        raise RecordMismatchError(
            f"the shards of {root} hold camera videos in different codecs ({codecs}): an older recorder "
            "wrote some of them. Move those shards aside and rerun to record them again. Nothing was merged."
        )
    if root.exists() and any(root.iterdir()):
        raise RecordError(
            f"--root {root} already exists; the merged dataset would overwrite it. Nothing changed."
        )
    if root.exists():
        root.rmdir()
    # One data file and one video file per shard, as recorded: packing them into lerobot's 100/200 MB
    # files rereads and rewrites the growing file at every shard (each parquet with one row group per
    # episode so far), quadratic in the shards: ~125 s of 1,000 episodes' merge, 35 s without (README).
    aggregate_datasets(
        repo_ids=[s.repo_id for s in shards],
        aggr_repo_id=cfg.repo_id,
        roots=[s.dataset_root() for s in shards],
        aggr_root=root,
        concatenate_videos=False,
        concatenate_data=False,
    )
    from lerobot.datasets import LeRobotDatasetMetadata

    total = LeRobotDatasetMetadata(cfg.repo_id, root=root).total_episodes
    write_provenance(root, cfg, episodes_done=total, next_slot=cfg.slots().stop)
    # episode indices changed, seeds did not
    if cfg.language:
        merge_sidecars([s.dataset_root() for s in shards], root)
        write_language_rows(root)
    else:
        merge_sidecars([s.dataset_root() for s in shards], root, name=OUTCOME_LINES)
    write_outcomes(root)  # episode indices changed in the merge
    write_dataset_card(root)
    return root


@contextlib.contextmanager
def stderr_to_log(path: Path) -> Iterator[TextIO]:
    """Sends stderr (fd 2) of this process, and of the workers it starts, to `path` for the block.

    datatrove's workers log every shard's pipeline banner and stats at INFO to stderr, between the
    progress bar's updates; with them in `path` (beside datatrove's own per-task logs) the terminal keeps
    only the bar.

    Yields:
        A text stream on the terminal's stderr, for the progress bar.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    sys.stderr.flush()
    terminal = os.dup(2)
    try:
        with open(path, "a") as log:
            os.dup2(log.fileno(), 2)
        with os.fdopen(os.dup(terminal), "w") as stream:
            yield stream
    finally:
        sys.stderr.flush()
        os.dup2(terminal, 2)
        os.close(terminal)


def _run_local(cfg: RecordConfig, executor, progress: bool) -> None:
    """Runs the local executor, its logs in the shards' log folder and one progress bar on the terminal."""
    with stderr_to_log(shard_dir(cfg.dataset_root()) / "logs" / TERMINAL_LOG) as terminal:
        stop = threading.Event()
        watcher = threading.Thread(target=watch_progress, args=(cfg, stop, terminal), daemon=True)
        if progress:
            watcher.start()
        try:
            executor.run()
        finally:
            stop.set()
            if watcher.is_alive():
                watcher.join()


def record_sharded(cfg: RecordConfig, local: bool = True, progress: bool = True) -> Path | None:
    """Runs (or resumes) a sharded recording; merges when all shards are done (local runs).

    The root, the settings of the shards already there and the lock are checked before any shard is
    started, and the lock is held until the merge is written.

    Returns:
        The merged dataset's root, or None when the shards were launched on SLURM.

    Raises:
        RecordError: A bad root, another recorder of it, or shards of other settings (nothing started).
    """
    root = cfg.dataset_root()
    with claim_root(cfg) as prov:
        if check_sharded(cfg, prov, shard_configs(cfg)):
            logger.info("%s is complete: nothing to do", root)
            return root
        executor = make_executor(cfg, local=local)
        if not local:
            executor.run()
            return None
        _run_local(cfg, executor, progress)
        return merge_shards(cfg)
