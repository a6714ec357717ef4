"""Pour's objects: containers with a cavity that holds the particles, and the particles themselves.

The containers have the outer shapes of the solid ones (`objects.GRASP_SHAPES`) with an open cavity at
the top; the bottle's cavity is a chamber under a conical shoulder, opening through a bored neck.
"""

from __future__ import annotations

import numpy as np
from robosuite.models.objects import CompositeObject
from robosuite.utils.mjcf_utils import add_to_dict

from dataset_builder.world.geoms import NEUTRAL, box, cylinder, ring
from dataset_builder.world.objects import CupShape

POUR_CAVITY_DEPTH = 0.034  # below the body's top: two layers of Pour's 16 particles with ~1 cm to spare
POUR_CAVITY_DEPTH_NARROW = 0.046  # the glass (radius < 33 mm) stacks them in three layers
POUR_CAVITY_DEPTH_BOTTLE = 0.05  # the bottle's chamber: two layers under a 13 mm conical shoulder
POUR_WALL = 0.006  # cavity wall thickness (the bottle's neck: `POUR_NECK_WALL`)
# The pour bottle's neck is 3 mm wider than the solid bottle's (22 vs 19 mm) with a 3 mm wall: a 38 mm
# bore is 3.2 particle diameters; the 28 mm bore of a 19 mm neck arched shut behind 4-7 particles.
POUR_NECK_RADIUS = 0.022
POUR_NECK_WALL = 0.003
POUR_CONE_ANGLE = np.deg2rad(25.0)  # the bottle's shoulder, off the axis (see `_cone`)
CAVITY_FRICTION = (0.5, 0.005, 1e-4)  # inside surfaces: particles slide out instead of sticking


def pour_cavity(shape: CupShape) -> tuple[float, float, float]:
    """(inner radius of the opening, cavity floor above the bottom, inner radius above the floor)."""
    r_open = shape.radius - POUR_WALL if shape.neck_radius is None else POUR_NECK_RADIUS - POUR_NECK_WALL
    depth = POUR_CAVITY_DEPTH if shape.radius >= 0.033 else POUR_CAVITY_DEPTH_NARROW
    if shape.neck_radius is not None:
        depth = POUR_CAVITY_DEPTH_BOTTLE
    return r_open, shape.height - shape.neck_height - depth, shape.radius - POUR_WALL


def _cone(d: dict, name: str, r_low: float, r_top: float, z_top: float, n: int, rgba, t: float = 0.003):
    """A conical shoulder (`n` tilted plates, `POUR_CONE_ANGLE` off the axis) up to r_top at z_top.

    On the low side of a container tipped by theta, a shoulder at angle b off the axis slopes down by
    theta - 90 - b degrees: a flat one (b = 90) traps the particles in its corner at any tilt short of
    upside down; at b = 25 they slide to the neck (friction angle ~31 deg) beyond ~150 deg of tilt.
    """
    b = POUR_CONE_ANGLE
    dr = r_low - r_top
    dz = dr / np.tan(b)
    length = np.hypot(dr, dz)
    half_w = 1.15 * r_low * np.sin(np.pi / n)
    tilt = np.pi / 2 - b  # plate x axis along the generatrix (outward and down), tilted from horizontal
    rm = (r_low + r_top) / 2 + t / 2 * np.cos(b)
    zm = z_top - dz / 2 + t / 2 * np.sin(b)
    for i in range(n):
        a = 2.0 * np.pi * i / n
        cz, sz, cy, sy = np.cos(a / 2), np.sin(a / 2), np.cos(tilt / 2), np.sin(tilt / 2)
        box(
            d,
            f"{name}{i}",
            (rm * np.cos(a), rm * np.sin(a), zm),
            (length / 2, half_w, t / 2),
            rgba,
            quat=(cz * cy, -sz * sy, cz * sy, sz * cy),
            friction=CAVITY_FRICTION,
        )


def make_pour_container(name: str, shape: CupShape, density: float = 400.0) -> CompositeObject:
    """A graspable container with a cavity that holds Pour's particles (outer shape of `make_container`).

    A solid lower body (up to `POUR_CAVITY_DEPTH` below the body's top, more for the narrow glass) that a
    side grasp holds: the grasp never touches the walls, so the thin-rim jam noted at
    `objects.make_container` does not arise. Above it, thick walls (a ring of boxes) around an open,
    shallow cavity with low-friction inside surfaces. The bottle's cavity is a chamber in its body under a
    shoulder plate, opening through a bored neck.

    Args:
        name: Unique object name in the model.
        shape: Its outer dimensions (one of `GRASP_SHAPES`).
        density: Material density (kg/m^3).

    Returns:
        A robosuite `CompositeObject` with one free joint.
    """
    d: dict = {}
    h, r = shape.height, shape.radius
    rgba = NEUTRAL
    z0 = -h / 2  # bottom
    _, solid, _ = pour_cavity(shape)
    cylinder(d, "body", (0, 0, z0 + solid / 2), r, solid / 2, rgba)
    body_h = h - shape.neck_height
    wall_h = body_h - solid
    n = 20
    ring(d, "w", r, r - POUR_WALL, z0 + solid + wall_h / 2, wall_h / 2, n, rgba, friction=CAVITY_FRICTION)
    if shape.neck_radius is not None:
        r_bore = POUR_NECK_RADIUS - POUR_NECK_WALL
        _cone(d, "sh", r - POUR_WALL, r_bore, z0 + body_h, n, rgba)
        plate = 0.002  # flat shoulder on top of the cone (the look of `make_container`'s bottle)
        ring(d, "sp", r - POUR_WALL, POUR_NECK_RADIUS, z0 + body_h - plate, plate, n, rgba)
        z_neck = z0 + body_h + shape.neck_height / 2
        half_neck = shape.neck_height / 2
        ring(d, "n", POUR_NECK_RADIUS, r_bore, z_neck, half_neck, n, rgba, friction=CAVITY_FRICTION)
    if shape.handle:
        box(d, "h0", (r + 0.022, 0, 0), (0.005, 0.006, 0.03), rgba)
        box(d, "h1", (r + 0.011, 0, 0.027), (0.012, 0.006, 0.005), rgba)
        box(d, "h2", (r + 0.011, 0, -0.027), (0.012, 0.006, 0.005), rgba)
    half_x = r + (0.03 if shape.handle else 0.0)
    return CompositeObject(
        name=name, total_size=(half_x, r, h / 2), locations_relative_to_center=True, density=density, **d
    )


PARTICLE_SOLREF = (0.004, 1.0)  # stiff contacts (2x the 2 ms step): at the default 0.02 s, particles falling
# at ~1.5 m/s sank through 6-8 mm bowl floors and came to rest on the table below them


def make_particle(name: str, radius: float = 0.006) -> CompositeObject:
    """One pourable particle (a small sphere; see the Pour notes on why not frictionless).

    Its collision geom has priority 1, so every contact of a particle (with a container, a bowl, the table
    or another particle) uses the particle's stiff `PARTICLE_SOLREF`.
    """
    d: dict = {}
    add_to_dict(
        d,
        geom_types="sphere",
        geom_locations=(0, 0, 0),
        geom_quats=(1, 0, 0, 0),
        geom_sizes=(radius,),
        geom_names="s",
        geom_rgbas=(0.9, 0.85, 0.6, 1.0),
        geom_frictions=(0.6, 0.005, 1e-4),
        geom_condims=3,
    )
    obj = CompositeObject(
        name=name, total_size=(radius, radius, radius), locations_relative_to_center=True, density=1100, **d
    )
    for geom in obj.get_obj().iter("geom"):
        if geom.get("group") == "0":
            geom.set("solref", f"{PARTICLE_SOLREF[0]} {PARTICLE_SOLREF[1]}")
            geom.set("priority", "1")
    return obj
