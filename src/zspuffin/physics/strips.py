"""The wing strips: the flow each strip sees, and its section loads (the section model).

Each strip's velocity is that of its mid-chord (body motion, and its wing's rate about the hinge)
relative to the local fluid: the blend of wind and current by the strip's wetted share, with the
wave orbital velocity in its wet share. Relative to the water alone (its uniform current) it
gives the added-mass terms (``added_mass``).

The section model is a property of the vehicle (``wing_aero.model``), chosen in one place,
``SECTION_MODELS``:

* ``unsteady`` / ``quasi-steady``: circulatory lift with Wagner lag (or without), the 360-degree
  polar, Garrick's leading-edge suction and the lifting line (``components.wing``);
* ``potential``: flat-plate normal drag and skin friction only (with the added mass, the wings
  as a passive body);
* ``paper-averaged``: the dry share keeps the quasi-steady polar (lift in flight), the wet share
  gets flat-plate drag and the paper's time-averaged flapping thrust.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax.numpy as jnp

from .. import environment as envm
from ..components.wing import lag_circulation, paper_averaged_thrust, section_loads
from ..core.rows import contract, cross_rows, dot_rows, lead_sum, project
from ..core.types import pytree
from .added_mass import kutta_corrections
from .geometry import shared_by_batch


@pytree
class StripFlow:
    u_fluid: tuple  # 3 rows (S, B): mid-chord velocity relative to the local (blended) fluid, m/s
    u_water: tuple  # 3 rows (S, B): relative to the water's uniform current, m/s
    omega_strip: tuple  # 3 rows (S, B): the strip's angular velocity (body and wing rate), rad/s
    normal_speed: object  # (S, B) u_fluid . n
    chord_speed: object  # (S, B) u_fluid . chord
    pitch_rate: object  # (S, B) omega_strip . pitch axis
    strip_rate: object  # (S, B) the strip's wing rate (None with ideal servos)
    image: object  # (S, B) the free surface's factor on the circulatory upwash (``free_surface``; 1 deep)


def strip_flow(env, k, g, im, pos, R, v, om, cur, wnd, t, strip_rate=None) -> StripFlow:
    """The flow at each strip's mid-chord at the immersion ``im`` (its wetted shares blend the
    media; its surface factors scale the circulatory upwash, ``free_surface``)."""
    r, n, ch, f_s = g.center, g.normal, g.chord_dir, im.strip_fraction
    v_f = tuple(wnd[i] + f_s * (cur[i] - wnd[i]) for i in range(3))
    if env.waves.amplitude.shape[0] > 0:  # static: wave orbital velocity at each strip
        orb = envm.orbital_velocity(env, jnp.stack([pos[i] + dot_rows(r, R[i]) for i in range(3)], -1), t)
        v_f = tuple(v_f[j] + f_s * (orb[..., 0] * R[0][j] + orb[..., 1] * R[1][j] + orb[..., 2] * R[2][j])
                    for j in range(3))
    om_r = cross_rows(om, r)
    u_body = tuple(v[i] + om_r[i] for i in range(3))
    if strip_rate is not None:
        u_body = tuple(u_body[i] + strip_rate * g.arm[i] for i in range(3))
    u_rel = tuple(u_body[i] - v_f[i] for i in range(3))
    u_w = tuple(u_body[i] - cur[i] for i in range(3))
    om_s = om if strip_rate is None else tuple(om[i] + strip_rate * k.axis[i] for i in range(3))
    adot = project(k.pitch, om, shared_by_batch(g, om[0])) if strip_rate is None else dot_rows(om_s, k.pitch)
    return StripFlow(u_rel, u_w, om_s, dot_rows(u_rel, n), dot_rows(u_rel, ch), adot, strip_rate, im.strip_circulation)


def _flat_plate(p, k, rho, flow):
    """Flat-plate normal drag and skin friction along the normal and the chord (S, B) each."""
    w, area = p.wings, k.chord * k.span
    col = lambda a: a.reshape(a.shape + (1,) * (flow.normal_speed.ndim - 1))
    wn, uc = flow.normal_speed, flow.chord_speed
    return (-0.5 * (rho * area) * (col(w.cd_normal) * wn * jnp.abs(wn)),
            -0.5 * (rho * area) * (col(w.cf_chord) * uc * jnp.abs(uc)))


def circulatory_sections(p, env, k, flow, f_s, wagner):
    """Lift, drag and moment of the polar with the circulation lagged by Wagner states (or not,
    quasi-steady), Garrick's leading-edge suction, the lifting line's induced velocity."""
    rho = envm.blend_density(env, f_s)
    mu = env.mu_air + f_s * (env.mu_water - env.mu_air)
    z = tuple(wagner)
    wn, uc, adot = flow.normal_speed, flow.chord_speed, flow.pitch_rate
    gam = lag_circulation(p.wing_aero, uc, 0.25 * k.chord * adot - wn, z, rho, mu, k.chord)
    f_n, f_c, m_p, zd = section_loads(p.wing_aero, p.wing_model, uc, wn, adot, k.induced @ gam, z, rho, mu, k.chord,
                                      k.span, flow.image)
    return f_n, f_c, m_p, jnp.stack(zd)


def flat_plate_sections(p, env, k, flow, f_s, wagner):
    f_n, f_c = _flat_plate(p, k, envm.blend_density(env, f_s), flow)
    return f_n, f_c, jnp.zeros_like(f_n), jnp.zeros_like(wagner)


def paper_averaged_sections(p, env, k, flow, f_s, wagner):
    d_n, d_c = _flat_plate(p, k, env.rho_water * f_s, flow)
    zero = jnp.zeros_like(flow.normal_speed)
    f_n, f_c, m_p, _ = section_loads(p.wing_aero, "quasi-steady", flow.chord_speed, flow.normal_speed, flow.pitch_rate,
                                     zero, (zero, zero), env.rho_air * (1.0 - f_s), env.mu_air + zero, k.chord, k.span)
    te_arm = p.wings.te_arm.reshape(p.wings.te_arm.shape + (1,) * (zero.ndim - 1))
    thrust = paper_averaged_thrust(p.wing_aero, env.rho_water, f_s, te_arm,
                                   zero if flow.strip_rate is None else flow.strip_rate, k.chord, k.span)
    return d_n + f_n, d_c + f_c + thrust, m_p, jnp.zeros_like(wagner)


@dataclasses.dataclass(frozen=True)
class SectionModel:
    """A wing-section model: per-strip loads along the normal, along the chord and about the pitch
    axis, and the Wagner-state rates, from ``(params, env, constants, flow, wetted share, Wagner
    states)``."""

    loads: Callable
    kutta: bool  # its circulation obeys the Kutta condition (added_mass.kutta_corrections apply)
    lagged: bool  # its Wagner states evolve (otherwise their rates are zero)


SECTION_MODELS = {
    "unsteady": SectionModel(circulatory_sections, kutta=True, lagged=True),
    "quasi-steady": SectionModel(circulatory_sections, kutta=True, lagged=False),
    "potential": SectionModel(flat_plate_sections, kutta=False, lagged=False),
    "paper-averaged": SectionModel(paper_averaged_sections, kutta=False, lagged=False),
}


def section_model(p) -> SectionModel:
    return SECTION_MODELS[p.wing_model]


def section_loads_of(p, env, k, g, flow, f_s, wagner, m_n):
    """The vehicle's section model's loads (f_n, f_c, m_p, Wagner rates), with its Kutta condition's
    changes to the strips' acyclic loads (``added_mass.kutta_corrections``) where it has one;
    m_n: the strips' normal added mass (S, B)."""
    section = section_model(p)
    f_n, f_c, m_p, z_dot = section.loads(p, env, k, flow, f_s, wagner)
    if section.kutta:
        d_c, d_p = kutta_corrections(k, g, flow, m_n)
        f_c, m_p = f_c + d_c, m_p + d_p
    return f_n, f_c, m_p, z_dot


def held_strip_wrench(k, g6, gc, f_n, f_c, m_p, matmul: bool):
    """The body wrench (6 rows) of held strips' loads along their normals (f_n), chords (f_c) and
    about their pitch axes (m_p), through the strips' rows g6 = [n, r x n], gc = [c, r x c]
    and [0, pitch] (``matmul``: one matrix product each, the geometry shared by the batch)."""
    a, b, c = contract(g6, f_n, matmul), contract(gc, f_c, matmul), contract(k.pitch, m_p, matmul)
    return [a[i] + b[i] for i in range(3)] + [a[i] + b[i] + c[i - 3] for i in range(3, 6)]


def strip_wrench(k, g, F, M, dynamic: bool):
    """The strips' loads (force and moment about each mid-chord, rows (S, B)) as a body wrench
    about the CG (6 rows) and, with dynamic servos, moments about the three hinges (3 rows)."""
    rF = cross_rows(g.center, F)
    body = [lead_sum(F[i]) for i in range(3)] + [lead_sum(rF[i] + M[i]) for i in range(3)]
    if not dynamic:
        return body, None
    hinge = k.onehot @ (dot_rows(g.arm, F) + dot_rows(k.axis, M))
    return body, [hinge[j] for j in range(3)]
