"""Object variation (thesis Table 4.3): geometric variants of every object, one compiled world each.

Mechanism: each variant is a `SceneShapes` (new radii and heights for the containers, bowls, Twist's
jar and Open's saucepan) that `BimanualTable` compiles like the standard one, and `WorldPool` keeps one
world per (task, variant). We chose compiling over scaling geoms of the compiled model at run time:
MuJoCo derives body mass, inertia, `geom_rbound`, `geom_aabb` and the per-body BVH of the collision
midphase from the geoms at compile time, and the composite objects are rings, cones and tilted plates
whose anisotropic scaling is not a scaling of their parts (a tilted box stretched in z is no box). A
compile costs ~2 s once per variant and process, for a small fixed catalogue; the experts read the
dimensions of the world they run in (`World.shapes`), never the standard tables.

Every variant stays within what the Robotiq85 (85 mm opening) and the experts allow:
- container radius 28..38 mm (76 mm wide at most where grasped; Pour's 16 particles need a cavity of at
  least 6 per layer, `pour_cavity`), height 11..19 cm (Exchange stacks two grippers on the object), and
  solid up to `MIN_POUR_SOLID` under Pour's cavity (the bottle's neck and chamber do not scale);
- bowls +-12 % in width, -25..+40 % in height; the jar body 28..36 mm radius; the saucepan 68..82 mm
  radius with its lid 7 mm wider (the lid still lands clear of the pan at `PLACE_DISTANCE`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from dataset_builder.world.objects import (
    BOWL_SHAPES,
    GRASP_SHAPES,
    JarShape,
    PanShape,
    SceneShapes,
)
from dataset_builder.world.pour_objects import pour_cavity

RADIUS_RANGE = (0.028, 0.038)  # graspable containers (see the module docstring)
HEIGHT_RANGE = (0.11, 0.19)
# Pour's side grasp closes 60 mm above the bottom with pads ~15 mm tall each way: the solid lower body of a
# Pour container (below its particle cavity) must reach this high. The bottle's neck and chamber do not
# shrink with it: the short and wide bottles (solid up to 50 and 58 mm) were gripped on the chamber's thin
# wall and flung away (object variation, Pour bottle 4/10). A variant too short gets taller by the missing
# solid height.
MIN_POUR_SOLID = 0.075


@dataclass(frozen=True)
class Proportions:
    """Scale factors of one variant: containers, bowls, jar and pan (radius, height) each."""

    radius: float
    height: float
    bowl_radius: float
    bowl_height: float
    jar_radius: float
    jar_height: float
    pan_radius: float
    pan_height: float


PROPORTIONS: dict[str, Proportions] = {
    "wide": Proportions(1.15, 0.90, 1.12, 0.80, 1.10, 0.95, 1.08, 0.90),
    "narrow": Proportions(0.88, 1.12, 0.90, 1.25, 0.90, 1.10, 0.92, 1.15),
    "tall": Proportions(0.95, 1.22, 1.00, 1.40, 0.95, 1.15, 1.00, 1.20),
    "short": Proportions(1.08, 0.85, 1.06, 0.75, 1.05, 0.92, 1.05, 0.85),
}
# The validation split's variants: other proportions than the test sets' (`PROPORTIONS`), so that choices
# made on object variation are never made on the variants a test set shows.
VAL_PROPORTIONS: dict[str, Proportions] = {
    "broad": Proportions(1.10, 0.95, 1.08, 0.88, 1.06, 0.97, 1.05, 0.95),
    "slim": Proportions(0.92, 1.06, 0.94, 1.15, 0.93, 1.05, 0.95, 1.08),
    "lanky": Proportions(0.97, 1.14, 0.97, 1.25, 0.97, 1.08, 0.98, 1.12),
    "squat": Proportions(1.04, 0.90, 1.03, 0.82, 1.03, 0.95, 1.03, 0.92),
}


def _clip(x: float, lo_hi: tuple[float, float]) -> float:
    return float(np.clip(x, *lo_hi))


def make_variant(name: str, p: Proportions) -> SceneShapes:
    """The `SceneShapes` of variant `name`: the standard objects rescaled by `p`, clipped to safe ranges."""
    grasp = {}
    for obj, s in GRASP_SHAPES.items():
        shape = replace(
            s,
            radius=_clip(s.radius * p.radius, RADIUS_RANGE),
            height=_clip(s.height * p.height, HEIGHT_RANGE),
        )
        missing = MIN_POUR_SOLID - pour_cavity(shape)[1]
        grasp[obj] = replace(shape, height=shape.height + missing) if missing > 0 else shape
    bowls = {b: (r * p.bowl_radius, h * p.bowl_height) for b, (r, h) in BOWL_SHAPES.items()}
    j = JarShape()
    jar_r = _clip(j.radius * p.jar_radius, (0.028, 0.036))
    jar_half = _clip(j.half_height * p.jar_height, (0.055, 0.07))
    jar = JarShape(
        radius=jar_r,
        half_height=jar_half,
        lid_radius=jar_r + 0.002,
        lid_half_height=j.lid_half_height,
        lid_offset=jar_half + j.lid_half_height,
        half_total=jar_half + 2 * j.lid_half_height,
    )
    pan_r = _clip(PanShape().radius * p.pan_radius, (0.068, 0.082))
    pan = PanShape(radius=pan_r, height=PanShape().height * p.pan_height, lid_radius=pan_r + 0.007)
    return SceneShapes(name=name, grasp=grasp, bowls=bowls, jar=jar, pan=pan)


VARIANTS: dict[str, SceneShapes] = {
    name: make_variant(name, p) for name, p in (PROPORTIONS | VAL_PROPORTIONS).items()
}
VARIANT_NAMES = tuple(PROPORTIONS)  # the variants of the train and test splits' object-variation sets
VAL_VARIANT_NAMES = tuple(VAL_PROPORTIONS)


def shapes_of(variant: str) -> SceneShapes:
    """The shapes of `variant` ("standard" or one of `VARIANT_NAMES`)."""
    if variant == "standard":
        return SceneShapes()
    if variant not in VARIANTS:
        raise ValueError(f"unknown object variant {variant!r}; valid: {['standard', *VARIANTS]}")
    return VARIANTS[variant]
