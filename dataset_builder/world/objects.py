"""Object models of the thesis (Fig. 4.1), built from MuJoCo primitives with robosuite's generated objects.

Every object is one rigid body with a free joint (the jar used for Twist adds a hinged lid; the saucepan's
lid is its own free body). Graspable containers are solid (see `make_container`); bowls and the saucepan
are hollow (a floor plus a ring of boxes, the trick of robosuite's `HollowCylinderObject`). Colors are
not baked in: the world recolors an object's visual geoms at run time (`World.set_color`), so one
compiled model serves every episode.

Sizes respect the Robotiq85 gripper (opening 85 mm): every graspable body is at most 76 mm wide where it
is grasped. Graspable objects have torsional friction (condim 4): without it a two-pad grasp is a free
pivot about the line between the pads, and a handed-over object swung 54-73 degrees in the receiver's hand.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from robosuite.models.objects import CompositeBodyObject, CompositeObject, CylinderObject

from dataset_builder.language.schema import Bowl, GraspObject
from dataset_builder.world.geoms import GRASP_CONDIM, GRASP_FRICTION, NEUTRAL, box, cylinder, ring


@dataclass(frozen=True)
class CupShape:
    """Dimensions of a cylinder-like container (meters).

    Attributes:
        radius: Radius of the body.
        height: Total height.
        neck_radius: If set, a narrower neck of this radius sits on top (bottle).
        neck_height: Height of that neck (part of `height`).
        handle: Whether a C-shaped handle sticks out along +x (mug).
    """

    radius: float
    height: float
    neck_radius: float | None = None
    neck_height: float = 0.0
    handle: bool = False


# The five graspable objects. Heights keep room for two grippers during Exchange (giver near the rim,
# receiver below it).
GRASP_SHAPES: dict[GraspObject, CupShape] = {
    GraspObject.MUG: CupShape(radius=0.035, height=0.11, handle=True),
    GraspObject.SODA_CAN: CupShape(radius=0.033, height=0.125),
    GraspObject.JAR: CupShape(radius=0.036, height=0.12),
    GraspObject.GLASS: CupShape(radius=0.030, height=0.13),
    GraspObject.BOTTLE: CupShape(radius=0.033, height=0.17, neck_radius=0.019, neck_height=0.045),
}

# Bowls: (half width or radius, height). Circular ones are rings, square ones four walls.
BOWL_SHAPES: dict[Bowl, tuple[float, float]] = {
    Bowl.BIG_CIRCULAR: (0.085, 0.05),
    Bowl.SMALL_CIRCULAR: (0.065, 0.045),
    Bowl.BIG_SQUARE: (0.08, 0.05),
    Bowl.SMALL_SQUARE: (0.06, 0.045),
}


def make_container(name: str, shape: CupShape, density: float = 400.0) -> CompositeObject:
    """Builds a graspable container (mug, can, jar, glass, bottle) centred on its bounding box.

    The body is a solid cylinder (plus the bottle's neck and the mug's handle). Hollow ring walls were
    measured to fail in Exchange: the Robotiq's closing curl pulls a thin rim up between its finger
    links, where it jams the release (10/20 handovers against 18/20 with a solid body).

    Args:
        name: Unique object name in the model.
        shape: Its dimensions.
        density: Material density (kg/m^3).

    Returns:
        A robosuite `CompositeObject` with one free joint.
    """
    d: dict = {}
    h = shape.height
    rgba = NEUTRAL
    body_h = h - shape.neck_height
    cylinder(d, "body", (0, 0, -h / 2 + body_h / 2), shape.radius, body_h / 2, rgba)
    if shape.neck_radius is not None:
        z_neck = -h / 2 + body_h + shape.neck_height / 2
        cylinder(d, "neck", (0, 0, z_neck), shape.neck_radius, shape.neck_height / 2, rgba)
    if shape.handle:
        r = shape.radius
        box(d, "h0", (r + 0.022, 0, 0), (0.005, 0.006, 0.03), rgba)
        box(d, "h1", (r + 0.011, 0, 0.027), (0.012, 0.006, 0.005), rgba)
        box(d, "h2", (r + 0.011, 0, -0.027), (0.012, 0.006, 0.005), rgba)
    half_x = shape.radius + (0.03 if shape.handle else 0.0)
    return CompositeObject(
        name=name,
        total_size=(half_x, shape.radius, h / 2),
        locations_relative_to_center=True,
        density=density,
        **d,
    )


def make_bowl(
    name: str, bowl: Bowl, density: float = 600.0, shape: tuple[float, float] | None = None
) -> CompositeObject:
    """Builds one of the four bowls (big/small x circular/square), open at the top.

    `shape` (half width or radius, height) overrides the bowl's `BOWL_SHAPES` entry (object variation).
    """
    r, h = BOWL_SHAPES[bowl] if shape is None else shape
    d: dict = {}
    wall, floor = 0.006, 0.008
    rgba = NEUTRAL
    if bowl in (Bowl.BIG_CIRCULAR, Bowl.SMALL_CIRCULAR):
        # A square floor would stick out of the ring. The table touches only an inscribed box; a round
        # plate 2 mm above the table closes the floor; the ring starts 1 mm up (24 boxes resting on the
        # table cost contacts and did nothing).
        inner = r - wall
        sq = inner / np.sqrt(2)
        box(d, "floor", (0, 0, -h / 2 + floor / 2), (sq, sq, floor / 2), rgba)
        plate = (floor - 0.002) / 2
        cylinder(d, "plate", (0, 0, -h / 2 + 0.002 + plate), inner + wall / 2, plate, rgba)
        ring(d, "w", r, inner, 0.0005, h / 2 - 0.0005, 24, rgba)
    else:
        box(d, "floor", (0, 0, -h / 2 + floor / 2), (r - wall * 0.5, r - wall * 0.5, floor / 2), rgba)
        for i, (x, y, sx, sy) in enumerate(
            [
                (r - wall / 2, 0, wall / 2, r),
                (-r + wall / 2, 0, wall / 2, r),
                (0, r - wall / 2, r, wall / 2),
                (0, -r + wall / 2, r, wall / 2),
            ]
        ):
            box(d, f"w{i}", (x, y, 0), (sx, sy, h / 2), rgba)
    return CompositeObject(
        name=name, total_size=(r, r, h / 2), locations_relative_to_center=True, density=density, **d
    )


TWIST_LID_OFFSET = 0.07  # lid centre above the twist jar's body centre


@dataclass(frozen=True)
class JarShape:
    """Dimensions of Twist's jar (meters): body radius and half height, lid radius and half height.

    `lid_offset` (lid centre above the body centre) is the body's half height plus the lid's; it is a
    field of its own so that the standard jar keeps its literal value (0.06 + 0.01 != 0.07 in floats).
    """

    radius: float = 0.032
    half_height: float = 0.06
    lid_radius: float = 0.034
    lid_half_height: float = 0.01
    lid_offset: float = TWIST_LID_OFFSET
    half_total: float = 0.08  # half the jar's overall height (body bottom to lid top)


@dataclass(frozen=True)
class PanShape:
    """Dimensions of Open's saucepan and its loose lid (meters)."""

    radius: float = 0.075
    height: float = 0.07
    lid_radius: float = 0.082


def make_twist_jar(name: str, shape: JarShape = JarShape()) -> CompositeBodyObject:  # noqa: B008 (frozen)
    """The jar of Twist: a solid body (fingertips tunnel through thin walls) and a lid on a z hinge.

    The lid angle relative to the jar is the hinge's qpos (joint `<name>_lid_hinge` after robosuite's
    naming), so success needs no pose arithmetic.
    """

    def part(part_name: str, radius: float, half_height: float, density: float) -> CylinderObject:
        return CylinderObject(
            name=part_name,
            size=(radius, half_height),
            rgba=NEUTRAL,
            friction=GRASP_FRICTION,
            density=density,
            joints=None,
        )

    body = part("body", shape.radius, shape.half_height, 500)
    lid = part("lid", shape.lid_radius, shape.lid_half_height, 400)
    jar = CompositeBodyObject(
        name=name,
        objects=[body, lid],
        object_locations=[(0, 0, 0), (0, 0, shape.lid_offset)],
        body_joints={
            lid.root_body: [
                {
                    "name": "lid_hinge",
                    "type": "hinge",
                    "axis": "0 0 1",
                    "damping": "0.02",
                    "frictionloss": "0.02",
                }
            ]
        },
        total_size=(shape.lid_radius, shape.lid_radius, shape.half_total),
    )
    # Torsional friction on the collision geoms (condim 4, like every held object): without it the jar
    # pivots freely about the holder's pad line when the twister lets go of the lid.
    for geom in jar.get_obj().iter("geom"):
        if geom.get("group") == "0":
            geom.set("condim", str(GRASP_CONDIM))
    return jar


def make_saucepan(name: str, shape: PanShape = PanShape()) -> CompositeObject:  # noqa: B008 (frozen)
    """A saucepan: a hollow ring with a floor and a long handle along -y."""
    d: dict = {}
    r, h = shape.radius, shape.height
    rgba = NEUTRAL
    box(d, "floor", (0, 0, -h / 2 + 0.005), (r * 0.9, r * 0.9, 0.005), rgba)
    ring(d, "w", r, r - 0.006, 0.0, h / 2, 24, rgba)
    box(d, "handle", (0, -(r + 0.06), h / 2 - 0.01), (0.012, 0.06, 0.006), rgba)
    return CompositeObject(
        name=name, total_size=(r, r, h / 2), locations_relative_to_center=True, density=800, **d
    )


SAUCEPAN_LID_KNOB = (0.015, 0.04)  # knob radius and height above the disk (the knob's top is the lid's top)


def make_saucepan_lid(name: str, radius: float = 0.082) -> CompositeObject:
    """The loose saucepan lid: a disk slightly wider than the pan plus a tall knob to grasp from the top.

    The knob is 4 cm tall so that a top-down grasp has the Robotiq pads (34 mm long) on the knob with the
    fingertips ~8 mm above the disk and the inner knuckles above the knob's top; with a 3 cm knob the
    knuckles landed on its top edge and the pads never closed on it.
    """
    d: dict = {}
    rgba = NEUTRAL
    knob_r, knob_h = SAUCEPAN_LID_KNOB
    disk_half = 0.004
    half = disk_half + knob_h / 2
    cylinder(d, "disk", (0, 0, -half + disk_half), radius, disk_half, rgba)
    cylinder(d, "knob", (0, 0, half - knob_h / 2), knob_r, knob_h / 2, rgba)
    return CompositeObject(
        name=name, total_size=(radius, radius, half), locations_relative_to_center=True, density=500, **d
    )


@dataclass(frozen=True)
class SceneShapes:
    """The dimensions of every object one compiled world holds (object variation swaps them).

    Attributes:
        name: "standard", or the name of an object-variation variant (`dataset_builder.world.variants`).
        grasp: Outer shape of each graspable container (solid and Pour versions alike).
        bowls: (half width or radius, height) of each bowl.
        jar: Twist's jar.
        pan: Open's saucepan and lid.
    """

    name: str = "standard"
    grasp: dict[GraspObject, CupShape] = field(default_factory=lambda: dict(GRASP_SHAPES))
    bowls: dict[Bowl, tuple[float, float]] = field(default_factory=lambda: dict(BOWL_SHAPES))
    jar: JarShape = JarShape()
    pan: PanShape = PanShape()


STANDARD_SHAPES = SceneShapes()
