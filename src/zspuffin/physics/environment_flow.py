"""The fluid the body's CG sees: wind and current blended by the vehicle's wetted share."""

from __future__ import annotations

from .. import environment as envm


def at_cg(env, v, cur, wnd, fbar):
    """Velocity of the CG relative to the blended fluid (3 rows) and the blended density."""
    return tuple(v[i] - (wnd[i] + fbar * (cur[i] - wnd[i])) for i in range(3)), envm.blend_density(env, fbar)
