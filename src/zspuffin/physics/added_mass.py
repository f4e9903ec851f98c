"""Added mass of the wetted hull ellipsoids and wing strips: mass-matrix blocks and Kirchhoff terms.

Body level (hull ellipsoids, Fossen 2011 eqs. 6.43, 10.1; NOTES.md item 1):

    M_A nu_dot + C_A(nu_r) nu_r + M_A [omega x v_c; 0],
    C_A(nu_r) nu_r = [omega x p1; omega x p2 + v_r x p1],  [p1; p2] = M_A nu_r

(the v_r x p1 part is the Munk moment; the last term is the uniform current's rate in body axes).
The coefficients are stored per 1000 kg/m^3. The hull's are scaled by rho_water / 1000 and its
wetted shares: in air the fuselage's aerodynamic coefficients ([aero], ``fuselage``) are the one
place for the air's loads on the hull, its Munk moment among them (``aero.cm_alpha``; at 15 m/s the
air's Munk moment on the hull is as large as the water's at 0.5 m/s), so the hull has no air added
mass here. The strips' are scaled
by the density of the fluid around them, rho_air + wetted share (rho_water - rho_air)
(``fluid_scale``): a foil's non-circulatory loads in air (Theodorsen's) need them, and their
Munk couple is the section model's (``kutta_corrections``).

The strips that move with the body (all of them with ideal servos, the wings held) are part of
this rigid body: their added mass joins the hull's in these terms. Where the wings turn relative
to the body (dynamic servos), each strip has its own:

Strip level (a rigid flat plate with fluid impulse P = m_n w n, H = I_p alpha_dot p about its
mid-chord): Kirchhoff's equations in the strip's frame give the loads F = -m_n (w' n + w omega_s
x n), M = -m_n w (u x n) - omega_s x H. The m_n g . nu' part of w' is in the mass matrix; the rest
(kappa) is a load here. Section models whose circulation obeys the Kutta condition take two parts
of these acyclic loads out (``kutta_corrections``). The strip's rows g9 = [n, r x n, h_g] and e9 = [0, p, h_e] have one hinge
entry each (every strip rides on one wing), so the hinge block of the 9x9 mass matrix is diagonal.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..core.rows import TRIL, cross_rows, dot_rows, lead_sum, sum_ordered, symmetric_rows
from .constants import PITCH_TRIL


def fluid_scale(env, wetted_share):
    """The density of the fluid around elements with these wetted shares, per 1000 kg/m^3 (the
    stored coefficients' density)."""
    return (env.rho_air + wetted_share * (env.rho_water - env.rho_air)) / 1000.0


def water_scale(env):
    return env.rho_water / 1000.0


def entry_scale(env):
    """d(fluid_scale)/d(wetted share): the added mass an element gains per unit share it wets."""
    return (env.rho_water - env.rho_air) / 1000.0


def hull_added_mass(k, env, ellipsoid_fraction):
    """The wetted ellipsoids' 6x6 added mass about the CG as rows M[i][j] (B,)."""
    m = k.ell_am @ (water_scale(env) * ellipsoid_fraction)
    return symmetric_rows({ij: m[i] for i, ij in enumerate(TRIL)})


def added_mass_coriolis(M, nu_r, omega, current_b):
    """C_A(nu_r) nu_r + M [omega x v_c; 0] (6 rows) for the added mass M (rows M[i][j])."""
    oc = cross_rows(omega, current_b)
    pa = [sum_ordered([M[i][j] * nu_r[j] for j in range(6)]) for i in range(6)]
    dcur = [sum_ordered([M[i][j] * oc[j] for j in range(3)]) for i in range(6)]
    c_a = cross_rows(omega, pa[:3]) + tuple(a + b for a, b in zip(cross_rows(omega, pa[3:]),
                                                                  cross_rows(nu_r[:3], pa[:3]), strict=True))
    return [c_a[i] + dcur[i] for i in range(6)]


def strip_added_masses(k, env, strip_fraction):
    """Normal added mass m_n (S, B) kg and pitch added inertia I_p (S, B) kg m^2 of the strips in
    the fluid around them."""
    scale = fluid_scale(env, strip_fraction)
    return scale * k.m_n, scale * k.i_p


def strip_kirchhoff_loads(k, g, flow, m_n, i_p, omega, current_b):
    """Kirchhoff's added-mass loads on each strip (force and moment, 3 rows (S, B) each), except
    the mass-matrix part."""
    n, th = g.normal, flow.strip_rate
    wn_w = dot_rows(flow.u_water, n)
    kappa = dot_rows(n, cross_rows(omega, current_b))
    if th is not None:
        kappa = th * (dot_rows(cross_rows(k.axis, n), flow.u_water) + dot_rows(n, cross_rows(flow.omega_strip, g.arm))) + kappa
    on = cross_rows(flow.omega_strip, n)
    F = [-(m_n * kappa) * n[i] - (m_n * wn_w) * on[i] for i in range(3)]
    un, op = cross_rows(flow.u_water, n), cross_rows(flow.omega_strip, k.pitch)
    M = [-(m_n * wn_w) * un[i] - (i_p * flow.pitch_rate) * op[i] for i in range(3)]
    return F, M


def kutta_corrections(k, g, flow, m_n):
    """What a section whose circulation obeys the Kutta condition changes in its strip's acyclic
    (Kirchhoff) loads: a force along the chord (S, B) and a moment about the pitch axis (S, B), to
    be added to the section's loads.

    * The acyclic edge suction, the chordwise part of -m_n w omega_s x n, is taken out: Garrick's
      leading-edge suction replaces it (``components.wing``).
    * The Munk couple's part about the pitch axis, -m_n w (u x n) . p, is taken out: with the Kutta
      condition the steady moment about mid-chord is (c/4) L, which the polar's lift at the quarter
      chord already gives; both together would count it twice (a steady centre of pressure at the
      leading edge in water). The polar's moment then holds at any incidence.
    * Theodorsen's non-circulatory moment about mid-chord, -m_n U (c/4) alpha_dot (U the chordwise
      speed, alpha_dot the nose-up pitch rate), is added: with the circulatory lift at the quarter
      chord of the upwash Q at the three-quarter chord, it completes Theodorsen's moment (the
      -I_p alpha_ddot part is in the mass matrix).

    The velocities are the strip's relative to the water (as in the Kirchhoff terms).
    """
    mw = m_n * dot_rows(flow.u_water, g.normal)
    suction = mw * dot_rows(cross_rows(flow.omega_strip, g.normal), g.chord_dir)
    u_chord = dot_rows(flow.u_water, g.chord_dir)
    moment = mw * dot_rows(cross_rows(flow.u_water, g.normal), k.pitch) - (0.25 * k.chord) * m_n * u_chord * flow.pitch_rate
    return suction, moment


def strip_rows(g):
    """The strips' body rows g6 = [n, r x n] (6 rows (S, B)) and hinge entries h_g = arm . n."""
    return tuple(g.normal) + cross_rows(g.center, g.normal), dot_rows(g.arm, g.normal)


def chord_rows(g):
    """The strips' body rows along their chords, gc = [c, r x c] (6 rows (S, B))."""
    return tuple(g.chord_dir) + cross_rows(g.center, g.chord_dir)


def held_strip_mass(k, g6):
    """Per strip, fully wetted, the lower triangle (TRIL) of its body-block added mass
    m_n g6 g6^T + I_p e e^T at a held geometry (21, S, B_g): the body block is then one
    contraction with the wetted shares in each derivative (``strip_mass_blocks``)."""
    pitch = dict(zip(PITCH_TRIL, range(len(PITCH_TRIL))))
    rows = []
    for ij in TRIL:
        e = k.m_n * g6[ij[0]] * g6[ij[1]]
        rows.append(e + k.pitch_mass[pitch[ij]][:, None] if ij in pitch else e)
    return jnp.stack(rows)


def strip_mass_blocks(k, env, m_n, strip_fraction, g6, gh=None, held_mass=None):
    """Blocks of sum_s m_n g9 g9^T + I_p e9 e9^T: the body block (dict of the lower triangle's
    rows), and with the hinge entries ``gh`` (dynamic servos) the body-hinge coupling B[i][j]
    (6 x 3 rows) and the hinge diagonal (3 rows). ``held_mass``: ``held_strip_mass`` of a held
    geometry (the same sums; with one geometry for the whole batch, a matrix product)."""
    if held_mass is not None:
        scale = fluid_scale(env, strip_fraction)
        if held_mass.shape[-1] == 1:  # static: one geometry for the batch
            m = held_mass[..., 0] @ scale
        else:
            m = lead_sum(jnp.moveaxis(held_mass * scale[None], 1, 0))
        return {ij: m[e] for e, ij in enumerate(TRIL)}, None, None
    mg = [m_n * g6[i] for i in range(6)]
    pm = k.pitch_mass @ fluid_scale(env, strip_fraction)  # (18, B)
    body = {ij: lead_sum(mg[ij[0]] * g6[ij[1]]) for ij in TRIL}
    for e, ij in enumerate(PITCH_TRIL):
        body[ij] = body[ij] + pm[e]
    if gh is None:
        return body, None, None
    mgh = m_n * gh
    h_mass = k.onehot @ (mgh * gh)
    hinge = [h_mass[j] + pm[15 + j] for j in range(3)]
    cpl = [k.onehot @ (mgh * g6[i]) for i in range(6)]
    coupling = [[cpl[i][j] + (pm[6 + 3 * (i - 3) + j] if i >= 3 else 0.0) for j in range(3)] for i in range(6)]
    return body, coupling, hinge
