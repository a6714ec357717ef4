"""Training and decoding throughput of the captioner: default (CPU) preset vs the thesis preset.

    python bench/train_speed.py                     # both presets, 1 thread
    python bench/train_speed.py --threads=2 --steps=20 --presets=cpu

Synthetic batches with the shapes the loader produces (cached regions 50 x 1280, joints T x 14, 27 tokens
of ~14 words), so the numbers measure the model, not the data pipeline. Prints training samples/s (one
AdamW step per batch, batch 32, dropout on) and beam-5 / greedy captions/s. The time from start to a
tag-metric target of a real training run is measured by ``bench/time_to_target.py RUN_DIR --test ROOT``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

import draccus
import torch

from robodesc.constants import (
    BATCH_GEOMETRY,
    BATCH_HELD,
    BATCH_JOINTS,
    BATCH_REGIONS,
    BATCH_ROLES,
    BATCH_TARGET,
    BATCH_TOKENS,
    BATCH_WHITE,
)
from robodesc.data.dataset import role_targets
from robodesc.data.grounding import GEOMETRY_NAMES, HELD_CROP, TARGET_CROP
from robodesc.data.vocab import EOS_ID, SOS_ID
from robodesc.models import make_model
from robodesc.models.captioner import CaptionerConfig


@dataclass
class BenchConfig:
    # Comma-separated presets of CaptionerConfig.preset
    presets: str = "cpu,thesis"
    # Timed training steps per preset (after 2 warm-up steps)
    steps: int = 10
    # Training batch size
    batch_size: int = 32
    # Captions decoded per timing (batched)
    decode_batch: int = 32
    # torch CPU threads
    threads: int = 1
    # Words per synthetic caption
    words: int = 14
    # Vocabulary size (the template captions use ~90 words)
    vocab_size: int = 96


# One Pour episode's tags: the role targets of every synthetic example.
TAGS = {
    "task": "pour", "action": "pour", "agent": "left robot", "color1": "red", "object1": "mug",
    "color2": "blue", "object2": "big square bowl", "direction": "front", "quantity": "fully",
}  # fmt: skip


def make_batch(cfg: CaptionerConfig, batch_size: int, words: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    tokens = torch.zeros(batch_size, cfg.max_len, dtype=torch.long)
    tokens[:, 0] = SOS_ID
    tokens[:, 1 : words + 1] = torch.randint(4, cfg.vocab_size, (batch_size, words), generator=g)
    tokens[:, words + 1] = EOS_ID
    batch = {
        BATCH_REGIONS: torch.rand(batch_size, cfg.n_regions, cfg.feature_dim, generator=g) * 3,
        BATCH_JOINTS: torch.randn(batch_size, cfg.n_joint_steps, cfg.trace_dim, generator=g),
        BATCH_TOKENS: tokens,
    }
    if cfg.grounded:  # the grounding a grounded model reads, at its shapes (the values do not matter)
        batch[BATCH_GEOMETRY] = torch.randn(batch_size, len(GEOMETRY_NAMES), generator=g)
        batch[BATCH_HELD] = torch.randint(0, 256, (batch_size, 3, HELD_CROP, HELD_CROP), dtype=torch.uint8)
        batch[BATCH_TARGET] = torch.randint(
            0, 256, (batch_size, 3, TARGET_CROP, TARGET_CROP), dtype=torch.uint8
        )
        batch[BATCH_WHITE] = torch.full((batch_size, 3), 250.0)
        batch[BATCH_ROLES] = torch.stack([role_targets(json.dumps(TAGS)) for _ in range(batch_size)])
    return batch


def bench_preset(name: str, bench: BenchConfig) -> dict[str, float]:
    cfg = CaptionerConfig.preset(name, vocab_size=bench.vocab_size)
    torch.manual_seed(0)
    model = make_model(cfg)
    opt = model.configure_optimizers(lr=1e-3)
    batch = make_batch(cfg, bench.batch_size, bench.words)
    model.train()

    def step() -> None:
        loss, _ = model(batch)
        loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)

    for _ in range(2):
        step()
    t0 = time.perf_counter()
    for _ in range(bench.steps):
        step()
    train_rate = bench.steps * bench.batch_size / (time.perf_counter() - t0)
    model.eval()
    dec = make_batch(cfg, bench.decode_batch, bench.words)
    rates = {}
    for strategy in ("beam", "greedy"):
        model.generate_ids(dec, strategy=strategy, max_len=4)  # warm-up
        t0 = time.perf_counter()
        # A random model rarely stops early: every caption runs the full max_len - 1 steps (worst case).
        model.generate_ids(dec, strategy=strategy)
        rates[strategy] = bench.decode_batch / (time.perf_counter() - t0)
    return {
        "params": model.num_parameters(),
        "train_samples_s": train_rate,
        "beam5_captions_s": rates["beam"],
        "greedy_captions_s": rates["greedy"],
    }


def main() -> None:
    bench = draccus.parse(BenchConfig)
    torch.set_num_threads(bench.threads)
    print(f"threads={bench.threads} batch={bench.batch_size} steps={bench.steps} torch={torch.__version__}")
    print(
        f"{'preset':8s} {'hidden':>6s} {'T':>4s} {'params':>10s} {'train samples/s':>16s} "
        f"{'beam-5 captions/s':>18s} {'greedy captions/s':>18s}"
    )
    for name in bench.presets.split(","):
        cfg = CaptionerConfig.preset(name)
        r = bench_preset(name, bench)
        print(
            f"{name:8s} {cfg.hidden:6d} {cfg.n_joint_steps:4d} {r['params']:10,d} "
            f"{r['train_samples_s']:16.1f} "
            f"{r['beam5_captions_s']:18.1f} {r['greedy_captions_s']:18.1f}"
        )


if __name__ == "__main__":
    main()
