"""The recording loop: episode slots -> scripted episodes -> a LeRobotDataset.

    slot k (0..N-1) --> task = tasks[k % len(tasks)], seed = split offset + base seed + k
        --> run_episode (world reset, objects placed, expert driven at 20 Hz, success read from the sim)
        --> failed? retry the slot with seed + seeding.ATTEMPT_STRIDE (reported, never written as a success)
        (a failure slot, `--failure_rate`: each try gets a fault; the first failure the simulator names
        is written as the failure it is; a try whose fault did not matter is retried, the last kept as
        the success it is when no try failed)
        --> add_frame x T (state, action, front image, tags, captions, seed) --> save_episode
    --> finalize --> language rows (paraphrases, steps, grounded VQA) --> meta/robodesc.json

`--language false` (`dataset_builder.rollout`): no tags, captions or language rows; the task is the
intended instruction and the simulator's success check goes to meta/ only.

A rerun continues a partial dataset at the same root from its next slot; a kill leaves it resumable.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from dataset_builder.dataset_io import open_dataset, quiet_ffmpeg, write_episode
from dataset_builder.language import Captions, generate
from dataset_builder.language.schema import Task
from dataset_builder.provenance import write_provenance
from dataset_builder.record_config import CONTROL_HZ, RecordConfig
from dataset_builder.root_guard import claim_root

logger = logging.getLogger(__name__)


@dataclass
class RecordSummary:
    """What a recording run did."""

    root: Path
    recorded: Counter = field(default_factory=Counter)
    attempts: Counter = field(default_factory=Counter)
    failures: list[dict] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    # Failure episodes written, by "task/phase" (`--failure_rate`).
    failed: Counter = field(default_factory=Counter)
    wall_s: float = 0.0
    resumed_from: int = 0
    # Episodes recorded by this run where `recorded` also counts earlier runs' (a resumed sharded run).
    this_run: int | None = None
    timings: Counter = field(default_factory=Counter)  # seconds: sim, render, write (encode + parquet)

    def success_rate(self, task: Task) -> float:
        """Successful episodes / attempts of a task (failure episodes written are not successes)."""
        failed = sum(n for k, n in self.failed.items() if k.split("/")[0] == task.value)
        return (self.recorded[task] - failed) / self.attempts[task] if self.attempts[task] else float("nan")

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
        if self.failed:
            kept = ", ".join(f"{k} {n}" for k, n in sorted(self.failed.items()))
            lines.append(f"  failure episodes written: {sum(self.failed.values())} ({kept})")
        new = n if self.this_run is None else self.this_run  # not the shards recorded by an earlier run
        rate = new / self.wall_s * 3600 if self.wall_s else 0.0
        lines.append(f"  this run: {new} episodes, wall time {self.wall_s:.1f} s, {rate:.0f} episodes/hour")
        return "\n".join(lines)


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
    with claim_root(cfg, wait=wait_for_lock) as prov:
        return _record(cfg, prov, progress, worlds, stop)


def _record_slot(cfg: RecordConfig, slot: int, worlds, choices, summary: RecordSummary):
    """Runs the tries of one episode slot; returns the episode to write, or None (the slot skipped).

    A success slot returns its first success. A failure slot (`RecordConfig.failure_slot`) gives every
    try a fault drawn from its seed and returns its first failure the simulator names; a success (the
    fault did not matter) is retried, and where no try fails the last success is returned, as the
    success it is (episode language reads only the recorded poses, not the world's present state).
    """
    from dataset_builder.episode import run_episode
    from dataset_builder.faults import draw_fault

    tasks = cfg.task_list()
    task = tasks[slot % len(tasks)]  # the global slot decides: shards record the same episodes
    failure_slot = cfg.failure_slot(slot)
    success = None
    for attempt in range(cfg.max_attempts):
        seed = cfg.slot_seed(slot, attempt)
        world = worlds.for_episode(task, seed, cfg.condition)
        fault = draw_fault(task, seed) if failure_slot else None
        ep = run_episode(
            world,
            task,
            seed,
            choices,
            record_every=CONTROL_HZ // cfg.fps,
            condition=cfg.condition,
            fault=fault,
        )
        summary.attempts[task] += 1
        if ep.success and not failure_slot:
            return ep
        if ep.failure is not None:
            summary.failed[f"{task.value}/{ep.failure[0].value}"] += 1
            return ep
        success = ep if ep.success else success
        reason = "its fault did not make it fail" if ep.success else ep.reason
        summary.failures.append({"slot": slot, "task": task.value, "seed": seed, "reason": reason})
        logger.warning("slot %d %s seed %d retried: %s", slot, task.value, seed, reason)
    if success is not None:  # a failure slot none of whose faults mattered: the success it is
        return success
    summary.skipped.append(slot)
    return None


def _write(cfg: RecordConfig, ds, ep, worlds, root: Path) -> None:
    """Writes one episode: its language (or, without language, its outcome line) on record first."""
    from dataset_builder.language_rows import append_language, episode_language
    from dataset_builder.rollout import OUTCOME_LINES, instruction, intended_tags, outcome_line

    if not cfg.language:  # a policy rollout: the task is the instruction, the outcome kept in meta/
        append_language(root, outcome_line(ep), name=OUTCOME_LINES)
        write_episode(ds, ep, Captions(instruction(intended_tags(ep)), []))
        return
    # the episode's language is on record before the episode itself (dataset_builder.language_rows)
    world = worlds.for_episode(ep.task, ep.seed, cfg.condition)  # the world it ran in (pooled)
    append_language(root, episode_language(world, ep, cfg.fps))
    write_episode(ds, ep, generate(ep.tags, seed=ep.seed))


def _record(
    cfg: RecordConfig, prov: dict | None, progress: bool, worlds, stop: Callable[[], bool] | None
) -> RecordSummary:
    import datasets

    from cards.dataset_card import write_dataset_card
    from dataset_builder.episode import WorldPool
    from dataset_builder.language_rows import write_language_rows
    from dataset_builder.outcomes import write_outcomes

    datasets.disable_progress_bars()  # lerobot's per-episode `Map` bars would bury ours
    quiet_ffmpeg()
    choices = cfg.choices()
    ds, next_slot = open_dataset(cfg, prov)
    end = cfg.slots().stop
    summary = RecordSummary(root=cfg.dataset_root(), resumed_from=next_slot - cfg.first_slot)
    if next_slot >= end:
        logger.info("%s already holds slots up to %d: nothing to do", summary.root, end)
        ds.finalize()
        return summary
    own_worlds = worlds is None
    if own_worlds:
        worlds = WorldPool(camera_size=cfg.camera_size, carry_particles=cfg.carry_particles)
    t0 = time.perf_counter()
    bar = tqdm(
        total=cfg.episodes, initial=summary.resumed_from, desc="recording", unit="ep", disable=not progress
    )
    try:
        for slot in range(next_slot, end):
            if stop is not None and stop():
                logger.warning("recording of %s stopped at slot %d (resumable)", summary.root, slot)
                break
            ep = _record_slot(cfg, slot, worlds, choices, summary)
            next_slot = slot + 1
            if ep is None:
                continue
            t_write = time.perf_counter()
            _write(cfg, ds, ep, worlds, summary.root)
            summary.timings["write_s"] += time.perf_counter() - t_write
            summary.timings["sim_s"] += ep.timings["sim_s"]
            summary.timings["render_s"] += ep.timings["render_s"]
            summary.recorded[ep.task] += 1
            bar.update(1)
            bar.set_postfix(success={t.value[:4]: f"{summary.success_rate(t):.2f}" for t in summary.attempts})
    finally:
        bar.close()
        # The slots done are on record before the files are closed: killed in between, the dataset is
        # unreadable (moved aside and re-recorded, or refused) rather than readable with a stale next slot,
        # whose rerun recorded the last episode a second time.
        write_provenance(summary.root, cfg, episodes_done=ds.meta.total_episodes, next_slot=next_slot)
        ds.finalize()
        if own_worlds:
            worlds.close()
    if cfg.language:
        write_language_rows(summary.root)
    write_outcomes(summary.root)
    write_dataset_card(summary.root)
    summary.wall_s = time.perf_counter() - t0
    return summary
