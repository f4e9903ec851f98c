"""Gravity and buoyancy: weight at the CG, Archimedes' force at the centre of the displaced volume.

    F = (-m g + rho_w g V) e_z,   M = rho_w g (sum V_i r_i) x e_z   (body axes, e_z inertial up)
"""

from __future__ import annotations

from ..core.rows import cross_rows, dot_rows
from ..core.types import Environment, VehicleParams


def gravity_and_buoyancy(p: VehicleParams, env: Environment, R, im):
    """Body wrench (6 rows) of gravity and buoyancy for the immersion ``im``."""
    g, ezr = env.gravity, R[2]
    grav, buoy = -p.mass * g, env.rho_water * g * im.volume
    force = tuple(grav * ezr[i] + buoy * ezr[i] for i in range(3))
    moment = tuple(env.rho_water * g * c for c in cross_rows(im.volume_moment, ezr))
    return force + moment


def buoyancy_hinge_moments(k, env, g, R, im):
    """Moments (3 rows) of the strips' buoyancy about their wings' hinges (dynamic servos): the
    displaced volume f V of each strip at its mid-chord, pushing up along e_z."""
    lift = (env.rho_water * env.gravity) * (im.strip_fraction * k.strip_vol) * dot_rows(g.arm, R[2])
    return [k.onehot[h] @ lift for h in range(3)]
