"""Latency of ``describe`` for one dataset episode, warm: the model loaded and the dataset indexed.

    python bench/describe_latency.py --root=DATASET --checkpoint=CKPT [--n_passes=0,100,500]

Each call decodes the episode's two frames, builds the inputs (backbone, grounding), decodes the
sentence by beam 5 and runs the stochastic passes of the per-word confidence (``--n_passes``); the
first call of each setting is a warm-up (the backbone is traced, the scene geometry compiled). Prints the
median and the fastest wall time over ``--repeats`` episodes, with the CPU time beside them: on a shared
machine the wall time also counts the waits for a core. Target (issue): <= 50 ms warm.
"""

from __future__ import annotations

import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import draccus  # noqa: E402
import torch  # noqa: E402

from robodesc.data import DatasetConfig, EpisodeIndex  # noqa: E402
from robodesc.describe import DescribeConfig, describe  # noqa: E402
from robodesc.evaluate import load_checkpoint  # noqa: E402


@dataclass
class BenchConfig:
    # A recorded dataset
    root: str = ""
    # A robodesc checkpoint
    checkpoint: str = ""
    # Stochastic passes per setting, comma-separated (1: the sentence and a single pass)
    n_passes: str = "1,100,500"
    # Episodes timed per setting
    repeats: int = 10
    # torch CPU threads
    threads: int = 1


def main() -> None:
    cfg = draccus.parse(BenchConfig)
    torch.set_num_threads(cfg.threads)
    loaded = load_checkpoint(cfg.checkpoint)
    dataset = DatasetConfig(root=cfg.root)
    index = EpisodeIndex.load(dataset)
    print(f"torch={torch.__version__} threads={cfg.threads} model {loaded[0].config.label} root={cfg.root}")
    for n_passes in (int(x) for x in cfg.n_passes.split(",")):
        walls, cpus = [], []
        for k in range(cfg.repeats + 1):
            episode = index.episode_ids[k % len(index)]
            run = DescribeConfig(checkpoint=cfg.checkpoint, dataset=dataset, episode=episode,
                                 n_passes=n_passes, num_threads=cfg.threads)  # fmt: skip
            w, c = time.perf_counter(), time.process_time()
            describe(run, loaded, index)
            if k:  # the first is the warm-up
                walls.append((time.perf_counter() - w) * 1000)
                cpus.append((time.process_time() - c) * 1000)
        print(
            f"describe, n_passes={n_passes:4d}: median {statistics.median(walls):7.1f} ms "
            f"(fastest {min(walls):7.1f} ms), CPU {statistics.median(cpus):7.1f} ms"
        )


if __name__ == "__main__":
    main()
