"""Record scripted bimanual episodes into a LeRobotDataset (the command line; `robodesc-record`).

    python -m dataset_builder.record --tasks pick,exchange --episodes 20 --root data/robodesc --seed 0
    python -m dataset_builder.record --condition=lighting --split=test --episodes 100 --root data/lighting
    python -m dataset_builder.record --episodes 10000 --workers 2 --root data/robodesc   # sharded

A generalization condition (`--condition`, `dataset_builder.conditions`) is its own dataset; its
perturbation of each episode is drawn from `default_rng([seed, 1])`, so provenance (the condition and
the seed) regenerates it. The recording loop is `dataset_builder.recorder`, the sharded one
`dataset_builder.distributed`; both check the root, the settings and the lock before any work
(`dataset_builder.root_guard`).

Loading it back: `LeRobotDataset("local/robodesc", root="data/robodesc")` (no network needed).
Add `--push_to_hub your-name/robodesc` to upload the finished dataset (`dataset_builder.push`); the default
never uploads.
"""

from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

from dataset_builder.cli import cli_main
from dataset_builder.push import PushError, check_push_target, push_dataset
from dataset_builder.record_config import (
    CONTROL_HZ,
    RecordCLIConfig,
    RecordConfig,
    RecordError,
    RecordMismatchError,
    parse_config,
)
from dataset_builder.recorder import RecordSummary, record

# The library API, importable from here as from its own modules.
__all__ = [
    "CONTROL_HZ",
    "RecordConfig",
    "RecordError",
    "RecordMismatchError",
    "RecordSummary",
    "main",
    "record",
]


def _record_sharded(cfg: RecordConfig) -> RecordSummary | None:
    """Runs a sharded recording; its summary, or None when the shards were launched on SLURM."""
    from dataset_builder.distributed import record_sharded, shard_summary, shards_done

    t0, before = time.perf_counter(), shards_done(cfg)[0]
    root = record_sharded(cfg, local=cfg.slurm_partition is None)
    if root is None:
        return None
    summary = shard_summary(cfg, root, wall_s=time.perf_counter() - t0)
    summary.this_run = sum(summary.recorded.values()) - before
    return summary


@cli_main(RecordError)
def main(argv: list[str] | None = None) -> int:
    """CLI entry point: records, prints the summary and how to load the dataset."""
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    cli = parse_config(RecordCLIConfig, argv)
    cfg = cli.recording()
    if cli.push_to_hub is not None:
        try:
            check_push_target(cli.push_to_hub)  # before hours of recording, not after
        except PushError as e:
            raise RecordError(f"--push_to_hub: {e}; nothing was recorded") from None
    if cfg.workers > 1 or cfg.slurm_partition:
        summary = _record_sharded(cfg)
        if summary is None:
            print("shards launched on SLURM; rerun this command when they are done to merge")  # noqa: T201
            if cli.push_to_hub is not None:
                print("--push_to_hub: nothing uploaded yet; the rerun that merges uploads")  # noqa: T201
            return 0
    else:
        summary = record(cfg)
    print(summary.report())  # noqa: T201
    print(  # noqa: T201
        f"load it with:\n  from lerobot.datasets import LeRobotDataset\n"
        f"  ds = LeRobotDataset({cfg.repo_id!r}, root={str(summary.root)!r})"
    )
    if cli.push_to_hub is not None:
        return push_recording(summary.root, cli.push_to_hub)
    return 0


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
