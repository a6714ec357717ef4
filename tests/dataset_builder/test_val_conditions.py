"""Validation conditions: val-split episodes draw from other ranges than the test sets' (no sim needed)."""

import numpy as np

from dataset_builder import conditions as C
from dataset_builder import seeding
from dataset_builder.world.variants import VAL_VARIANT_NAMES, VARIANT_NAMES


def _seeds(split, condition, n=300):
    return [seeding.episode_seed(split, condition, 0, k) for k in range(n)]


def test_val_lighting_and_motion_come_from_their_own_ranges():
    for split, tint, yaw in (
        ("val", C.VAL_LIGHT_TINT, C.VAL_MOTION_YAW),
        ("test", C.LIGHT_TINT, C.MOTION_YAW),
    ):
        colors = np.array([C.draw_perturbation(C.LIGHTING, s).light.color for s in _seeds(split, C.LIGHTING)])
        assert tint[0] <= colors.min() and colors.max() <= tint[1]
        yaws = np.abs(
            [C.draw_perturbation(C.MOTION_VARIATION, s).yaw for s in _seeds(split, C.MOTION_VARIATION)]
        )
        assert yaw[0] <= yaws.min() and yaws.max() <= yaw[1]
    val = np.array([C.draw_perturbation(C.LIGHTING, s).light.color for s in _seeds("val", C.LIGHTING)])
    assert val.min() > C.LIGHT_TINT[0]  # the test sets' darkest tints never reach a validation episode
    assert C.VAL_MOTION_YAW != C.MOTION_YAW and C.VAL_LIGHT_INTENSITY != C.LIGHT_INTENSITY


def test_val_object_variants_are_not_the_test_variants():
    val = {C.draw_perturbation(C.OBJECT_VARIATION, s).variant for s in _seeds("val", C.OBJECT_VARIATION)}
    test = {C.draw_perturbation(C.OBJECT_VARIATION, s).variant for s in _seeds("test", C.OBJECT_VARIATION)}
    assert val == set(VAL_VARIANT_NAMES) and test == set(VARIANT_NAMES) and not val & test


def test_provenance_names_the_ranges_of_its_split():
    assert C.describe(C.LIGHTING, "val")["lighting"]["tint"] == C.VAL_LIGHT_TINT
    assert C.describe(C.LIGHTING, "test")["lighting"]["tint"] == C.LIGHT_TINT
    assert set(C.describe(C.OBJECT_VARIATION, "val")["object_variants"]) == set(VAL_VARIANT_NAMES)
