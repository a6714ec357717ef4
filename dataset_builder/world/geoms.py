"""The geoms objects are built of: boxes, cylinders and rings of boxes, with grasp friction by default.

Each appends one geom (or a ring of them) to the `CompositeObject` keyword dict `d` being built.
Graspable surfaces have torsional friction (condim 4): without it a two-pad grasp is a free pivot.
"""

from __future__ import annotations

import numpy as np
from robosuite.utils.mjcf_utils import add_to_dict

NEUTRAL = (0.8, 0.8, 0.8, 1.0)  # colors are set at run time (`World.set_color`)
GRASP_FRICTION = (1.5, 0.05, 1e-4)
GRASP_CONDIM = 4


def ring(
    d: dict,
    name: str,
    r_out: float,
    r_in: float,
    z: float,
    half_h: float,
    n: int,
    rgba,
    friction=GRASP_FRICTION,
) -> None:
    """Appends `n` boxes approximating a cylindrical shell (radii r_in..r_out) centred at height z."""
    half_w = r_out * np.sin(np.pi / n)  # tangential half width, so neighbouring boxes touch at r_out
    half_t = (r_out - r_in) / 2.0
    rc = r_in + half_t
    for i in range(n):
        a = 2.0 * np.pi * i / n
        add_to_dict(
            d,
            geom_types="box",
            geom_locations=(rc * np.cos(a), rc * np.sin(a), z),
            geom_quats=(np.cos(a / 2), 0, 0, np.sin(a / 2)),
            geom_sizes=(half_t, half_w, half_h),
            geom_names=f"{name}{i}",
            geom_rgbas=rgba,
            geom_frictions=friction,
            geom_condims=GRASP_CONDIM,
        )


def box(d: dict, name: str, pos, size, rgba, quat=(1, 0, 0, 0), friction=GRASP_FRICTION) -> None:
    """Appends one box (half sizes `size`) at `pos`."""
    add_to_dict(
        d,
        geom_types="box",
        geom_locations=tuple(pos),
        geom_quats=quat,
        geom_sizes=tuple(size),
        geom_names=name,
        geom_rgbas=rgba,
        geom_frictions=friction,
        geom_condims=GRASP_CONDIM,
    )


def cylinder(d: dict, name: str, pos, radius: float, half_h: float, rgba) -> None:
    """Appends one upright cylinder at `pos`."""
    add_to_dict(
        d,
        geom_types="cylinder",
        geom_locations=tuple(pos),
        geom_quats=(1, 0, 0, 0),
        geom_sizes=(radius, half_h),
        geom_names=name,
        geom_rgbas=rgba,
        geom_frictions=GRASP_FRICTION,
        geom_condims=GRASP_CONDIM,
    )
