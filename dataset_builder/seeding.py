"""Seed ranges: which seeds a recording's episodes get, disjoint per split and per condition.

Try `a` of episode slot `k` of a recording with base seed `s` gets the seed

    block(split, condition) + s + k + a * ATTEMPT_STRIDE

with `s + k < ATTEMPT_STRIDE` and `a < MAX_ATTEMPTS`, so every block holds the seeds
`[block, block + BLOCK_SIZE)` and no seed of one block is a seed of another. The standard train and
test splits keep the offsets 0 and 10,000,000 (older datasets stay valid); val lies between train and
test in the order of the splits' use and on its own block; every generalization condition has blocks
of its own (its test set is not the test split's scenes re-lit or turned).
"""

from __future__ import annotations

ATTEMPT_STRIDE = 1_000_000  # retry a of slot k uses seed k + a * stride: disjoint from every first try
MAX_ATTEMPTS = 10  # tries per slot at most, so a block spans ATTEMPT_STRIDE * MAX_ATTEMPTS seeds
BLOCK_SIZE = ATTEMPT_STRIDE * MAX_ATTEMPTS
SPLITS = ("train", "val", "test")
# Block of each split inside a condition's range (train 0 and test 10M as recorded before val existed).
SPLIT_BLOCK = {"train": 0, "test": 1, "val": 2}
# Range of each condition: standard first, then one range of len(SPLITS) blocks per generalization set.
CONDITION_RANGE = {
    "standard": 0,
    "cogent_action": 1,
    "lighting": 2,
    "object_variation": 3,
    "motion_variation": 4,
}
SEED_LIMIT = 2**32  # robosuite seeds numpy's global generator, which takes seeds below 2**32


def split_offset(split: str, condition: str = "standard") -> int:
    """The first seed of the block of `split` under `condition`.

    Raises:
        ValueError: An unknown split or condition.
    """
    if split not in SPLIT_BLOCK:
        raise ValueError(f"unknown split {split!r}; valid: {list(SPLITS)}")
    if condition not in CONDITION_RANGE:
        raise ValueError(f"unknown condition {condition!r}; valid: {list(CONDITION_RANGE)}")
    return (CONDITION_RANGE[condition] * len(SPLITS) + SPLIT_BLOCK[split]) * BLOCK_SIZE


def episode_seed(split: str, condition: str, base_seed: int, slot: int, attempt: int = 0) -> int:
    """The seed of try `attempt` of slot `slot` (module docstring).

    Raises:
        ValueError: `base_seed + slot` or `attempt` outside the block.
    """
    if not 0 <= base_seed + slot < ATTEMPT_STRIDE:
        raise ValueError(f"seed + slot must be in [0, {ATTEMPT_STRIDE}); got {base_seed + slot}")
    if not 0 <= attempt < MAX_ATTEMPTS:
        raise ValueError(f"attempt must be in [0, {MAX_ATTEMPTS}); got {attempt}")
    return split_offset(split, condition) + base_seed + slot + attempt * ATTEMPT_STRIDE


def block_of(seed: int) -> tuple[str, str]:
    """The (split, condition) whose block holds `seed`."""
    index, _ = divmod(seed, BLOCK_SIZE)
    cond, block = divmod(index, len(SPLITS))
    split = next(s for s, b in SPLIT_BLOCK.items() if b == block)
    return split, next(c for c, r in CONDITION_RANGE.items() if r == cond)


def describe() -> dict:
    """The seeding rule for a dataset's provenance and card."""
    return {
        "slot_seed": "split_offset(split, condition) + seed + slot + attempt * attempt_stride",
        "attempt_stride": ATTEMPT_STRIDE,
        "max_attempts": MAX_ATTEMPTS,
        "block_size": BLOCK_SIZE,
        "split_offsets": {c: {s: split_offset(s, c) for s in SPLITS} for c in CONDITION_RANGE},
    }
