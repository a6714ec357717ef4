"""Seed blocks: train, val, test and the generalization sets never share a seed, retries included."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dataset_builder import seeding
from dataset_builder.record import RecordConfig, RecordError

BLOCKS = [(s, c) for c in seeding.CONDITION_RANGE for s in seeding.SPLITS]


@given(
    a=st.sampled_from(BLOCKS),
    b=st.sampled_from(BLOCKS),
    slot_a=st.integers(0, seeding.ATTEMPT_STRIDE - 1),
    slot_b=st.integers(0, seeding.ATTEMPT_STRIDE - 1),
    try_a=st.integers(0, seeding.MAX_ATTEMPTS - 1),
    try_b=st.integers(0, seeding.MAX_ATTEMPTS - 1),
)
def test_seeds_of_two_blocks_never_meet(a, b, slot_a, slot_b, try_a, try_b):
    sa = seeding.episode_seed(*a, base_seed=0, slot=slot_a, attempt=try_a)
    sb = seeding.episode_seed(*b, base_seed=0, slot=slot_b, attempt=try_b)
    assert seeding.block_of(sa) == a and seeding.block_of(sb) == b
    if a != b:
        assert sa != sb
    elif (slot_a, try_a) != (slot_b, try_b):
        assert sa != sb  # within a block: a retry never repeats another slot's seed


def test_every_seed_fits_numpy_and_the_old_offsets_hold():
    last = max(seeding.split_offset(s, c) for s, c in BLOCKS) + seeding.BLOCK_SIZE - 1
    assert last < seeding.SEED_LIMIT
    assert seeding.split_offset("train") == 0 and seeding.split_offset("test") == 10_000_000
    assert 0 < seeding.split_offset("val") != seeding.split_offset("test")


def test_a_generalization_set_is_not_the_test_splits_scenes():
    test = {seeding.episode_seed("test", "standard", 0, k) for k in range(200)}
    for cond in ("cogent_action", "lighting", "object_variation", "motion_variation"):
        assert test.isdisjoint(seeding.episode_seed("test", cond, 0, k) for k in range(200))


def test_record_config_uses_the_blocks_and_refuses_what_leaves_them():
    cfg = RecordConfig(split="val", condition="lighting", episodes=3)
    assert cfg.slot_seed(2, 1) == seeding.split_offset("val", "lighting") + 2 + seeding.ATTEMPT_STRIDE
    with pytest.raises(RecordError, match="--max_attempts"):
        RecordConfig(max_attempts=seeding.MAX_ATTEMPTS + 1)
    with pytest.raises(RecordError, match="--split"):
        RecordConfig(split="holdout")
    with pytest.raises(ValueError, match="attempt"):
        seeding.episode_seed("train", "standard", 0, 0, seeding.MAX_ATTEMPTS)
