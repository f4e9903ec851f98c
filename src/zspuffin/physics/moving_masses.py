"""Masses riding on the wings (motors, propellers, ESCs, wing shells) as point masses that turn with
their wing: the change they make to the rigid body of the vehicle at zero wing angles.

The vehicle's rigid-body terms (``rigid_body``: mass, inertia about the CG, C_RB) are those of the
whole vehicle with its wings at zero angle, where the body frame's origin is the CG. A point mass m
at r(theta) on a wing with hinge axis a moves with the body and its wing rate: its velocity is
J nu = v + omega x r + theta' e, with e = a x (r - r_hinge), and its acceleration J nu' + kappa,

    kappa = omega x v + omega x (omega x r) + 2 theta' omega x e + theta'^2 a x e.

It adds m J^T J to the (9x9, or with the wings held 6x6) mass matrix and -m J^T kappa + J^T m g to
the generalised force. The zero-angle rigid body already holds each mass at r0 = r(0) with
theta' = 0 (it is the sum of m [I, -S(r0); S(r0), -S(r0)^2] and of m [kappa0; r0 x kappa0] over its
particles), so what is added here is the difference between the two: zero with the wings at zero
angle and at rest. The masses' own inertia about their centres stays body-fixed (a named
shortcut, docs/model.md). The CG moves by sum m (r - r0) / M.
"""

from __future__ import annotations

from ..core.rows import TRIL, cross_rows, dot_rows, lead_sum


def _body_block(r, translation: bool = False):
    """Lower-triangle entries (i >= j) of a unit point mass's body block at r (3 rows):
    [3:6, 0:3] = S(r) (S(r) x = r x x), [3:6, 3:6] = |r|^2 I - r r^T and, with ``translation``,
    [0:3, 0:3] = I (the identity entries as 1.0)."""
    s = [[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]]
    rr = dot_rows(r, r)
    out = {}
    for i, j in TRIL:
        if i < 3:
            if translation:
                out[(i, j)] = 1.0 if i == j else 0.0
            continue
        a = i - 3
        out[(i, j)] = s[a][j] if j < 3 else (rr if a == j - 3 else 0.0) - r[a] * r[j - 3]
    return out


def point_mass_blocks(m, r, e, onehot, hinges: bool):
    """Mass-matrix blocks of point masses m (P, B) at r (3 rows (P, B)) moving e (3 rows) per unit
    rate of wing ``onehot`` (3 rows (P, 1)): the whole body block (dict of rows), and with
    ``hinges`` the body-hinge coupling (6 x 3 rows) and hinge diagonal (3 rows)."""
    blk = _body_block(r, translation=True)
    body = {ij: lead_sum(m * blk[ij]) for ij in TRIL}
    if not hinges:
        return body, None, None
    rows = tuple(e) + cross_rows(r, e)
    coupling = [[lead_sum(m * onehot[h] * rows[i]) for h in range(3)] for i in range(6)]
    return body, coupling, [lead_sum(m * onehot[h] * dot_rows(e, e)) for h in range(3)]


def point_mass_forces(m, r, e, axis, grav, v, om, rate=None):
    """The force on each point mass of gravity less its inertia, m (g - kappa) (3 rows (P, B)),
    kappa = omega x v + omega x (omega x r) (+ 2 theta' omega x e + theta'^2 a x e with the
    masses' wing rates ``rate``)."""
    kap = tuple(a + b for a, b in zip(cross_rows(om, v), cross_rows(om, cross_rows(om, r)), strict=True))
    if rate is not None:
        oe, ae = cross_rows(om, e), cross_rows(axis, e)
        kap = tuple(kap[i] + 2.0 * rate * oe[i] + rate * rate * ae[i] for i in range(3))
    return tuple(m * (grav[i] - kap[i]) for i in range(3))


def generalised(f, r, e=None, onehot=None):
    """Forces f (3 rows (P, B)) at points r as a body wrench (6 rows) and, with the points' motion
    per wing rate e and their wings ``onehot``, hinge moments (3 rows; else None)."""
    mom = cross_rows(r, f)
    body = [lead_sum(f[i]) for i in range(3)] + [lead_sum(mom[i]) for i in range(3)]
    if e is None:
        return body, None
    ef = dot_rows(e, f)
    return body, [lead_sum(onehot[h] * ef) for h in range(3)]


def moving_mass_blocks(k, g, hinges: bool):
    """The masses' change of the mass matrix at the geometry g: the body block's lower triangle
    (dict of rows (B,); the translational entries do not change) and, with ``hinges`` (dynamic
    servos), the body-hinge coupling (6 x 3 rows) and the hinge diagonal (3 rows)."""
    m = k.point_mass
    now, zero = _body_block(g.mass_center), _body_block(k.mass_r0)
    body = {ij: lead_sum(m * (now[ij] - zero[ij])) for ij in now}
    if not hinges:
        return body, None, None
    _, coupling, hinge = point_mass_blocks(m, g.mass_center, g.mass_arm, k.mass_onehot, True)
    return body, coupling, hinge


def moving_mass_loads(k, g, env, R, v, om, rate=None):
    """The masses' change of the generalised force: inertial (-m J^T kappa against the zero-angle
    body's -m J0^T kappa0) and gravity's moment about the moved CG; body rows (6) and, with the
    masses' wing rates ``rate`` (P, B; dynamic servos), hinge rows (3; else None)."""
    m, r, r0 = k.point_mass, g.mass_center, k.mass_r0
    grav = tuple(-env.gravity * c for c in R[2])  # gravity's acceleration in body axes
    f_now = point_mass_forces(m, r, g.mass_arm, k.mass_axis, grav, v, om, rate)
    f_zero = point_mass_forces(m, r0, None, None, grav, v, om)
    now, hinge = generalised(f_now, r, g.mass_arm if rate is not None else None, k.mass_onehot)
    zero, _ = generalised(f_zero, r0)
    return [a - b for a, b in zip(now, zero, strict=True)], hinge


def cg_shift(k, g, total_mass):
    """The CG's displacement from the body origin (3 rows (B,)), m: sum m (r - r0) / M."""
    return [lead_sum(k.point_mass * (g.mass_center[i] - k.mass_r0[i])) / total_mass for i in range(3)]
