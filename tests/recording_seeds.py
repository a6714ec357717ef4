"""Base seeds for test recordings with `--failure_rate`, found from the slot draws alone (no simulation)."""

from __future__ import annotations


def mixed_failure_seed(rate: float, episodes: int, tasks: str = "pick", **cfg) -> int:
    """A base seed whose slots hold both failure and success slots (drawn, not simulated)."""
    from dataset_builder.record import RecordConfig

    for seed in range(100):
        config = RecordConfig(tasks=tasks, episodes=episodes, seed=seed, failure_rate=rate, **cfg)
        slots = [config.failure_slot(k) for k in range(episodes)]
        if any(slots) and not all(slots):
            return seed
    raise AssertionError("no mixed seed in 0..99")
