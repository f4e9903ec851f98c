"""The fluid the body's CG sees: wind and current blended by the vehicle's wetted share."""

from __future__ import annotations

import jax.numpy as jnp

from .. import environment as envm
from ..core.rows import body_rows


def wind_rows(env, R, pos, t):
    """The air's velocity at the CG (the mean wind and the gusts passing there) in body axes, as
    rows; the gusts are taken as uniform over the vehicle (their scale lengths are metres to tens
    of metres, the vehicle half a metre)."""
    return body_rows(R, envm.wind_at(env, jnp.asarray(pos[0]), jnp.asarray(pos[1]), t))


def at_cg(env, v, cur, wnd, fbar):
    """Velocity of the CG relative to the blended fluid (3 rows) and the blended density."""
    return tuple(v[i] - (wnd[i] + fbar * (cur[i] - wnd[i])) for i in range(3)), envm.blend_density(env, fbar)
