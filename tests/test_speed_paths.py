"""The fast paths of the passive model compute the same physics as the general code.

They compare paths on whatever the shipped vehicle currently is (no hard-coded numbers):
the passive branch of ``derivative_held`` against its per-strip formulation, the batched
kernel (``zspuffin.batch``) against ``derivative_held``, and ``passive_rollout`` against
``jax.vmap(rollout)`` after a few hundred RK4 steps through the free surface.
"""

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zspuffin import (
    Hold,
    make_environment,
    make_state,
    regular_wave,
    rollout,
    zero_controls,
)
from zspuffin.batch import passive_derivative, passive_rollout
from zspuffin.components.polar import log10, polar_coefficients
from zspuffin.components.wing import atan2
from zspuffin.dynamics import derivative_held, hold_controls, solve_mass_blocks, solve_spd_ldl, wing_geometry
from zspuffin.frames import rotate_about_axis
from zspuffin.params import load_vehicle
from zspuffin.sim import STATUS_NONFINITE, STATUS_OK, to_dtype
from zspuffin.types import Controls, complete_state, replace

PASSIVE = {"wing_aero.model": "potential", "servos.model": "ideal"}
P = load_vehicle(overrides=PASSIVE)
CALM = make_environment()
ROUGH = make_environment(waves=regular_wave(0.2, 2.0, direction_rad=0.4), current_e=(0.3, 0.1, 0.0),
                         wind_e=(2.0, -1.0, 0.0))
# in the air, crossing the surface (tilted, moving, rotors turning), submerged, dropping in
STATES = [
    make_state((0.0, 0.0, 0.6)),
    make_state((0.0, 0.0, 0.02), (0.1, 0.2, 0.3), (0.3, 0.1, -0.5), (0.2, -0.3, 0.4), rotor_speed=(50.0, -20.0)),
    make_state((1.0, -2.0, -0.3), (0.5, -0.2, 0.0), (1.0, 0.0, 0.2), (0.0, 0.5, -0.1)),
    make_state((0.0, 0.0, 0.1), (0.0, 0.3, 0.0), (0.5, 0.0, -1.5)),
]
CONTROLS = Controls(wing_angle_rad=jnp.array([0.2, -0.1, 0.3]), throttle=jnp.zeros(2))


def _close(a, b, rtol, atol):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol)


@pytest.mark.parametrize("env", [CALM, ROUGH], ids=["calm", "waves-current-wind"])
@pytest.mark.parametrize("controls", [zero_controls(), CONTROLS], ids=["wings-zero", "wings-set"])
def test_passive_derivative_paths_agree(env, controls):
    wg = hold_controls(P, controls)
    for s in STATES:
        s = complete_state(P, s)
        fast = derivative_held(P, env, s, wg, 0.3)
        general = derivative_held(P, env, s, wg, 0.3, _general=True)
        kernel = passive_derivative(P, env, s, controls, 0.3)
        scale = float(jnp.max(jnp.abs(general.omega_b))) + 1.0
        _close(fast, general, 1e-9, 1e-10 * scale)
        _close(kernel, fast, 1e-12, 1e-13 * scale)


def _batch(states):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *[complete_state(P, s) for s in states])


@pytest.mark.parametrize("env", [CALM, ROUGH], ids=["calm", "waves-current-wind"])
def test_passive_rollout_matches_vmap_of_rollout(env):
    batch = _batch(STATES)
    ref = jax.jit(jax.vmap(lambda s: rollout(P, env, s, Hold(), CONTROLS, 0.3)))(batch)
    out = passive_rollout(P, env, batch, CONTROLS, 0.3, record=True)
    _close(out.final_state, ref.final_state, 1e-9, 1e-11)
    _close(out.states, ref.state, 1e-9, 1e-11)
    np.testing.assert_array_equal(out.status, ref.status)
    np.testing.assert_allclose(out.time, ref.time[0], rtol=0, atol=1e-15)



def test_passive_rollout_with_rotors_running_matches_vmap_of_rollout():
    """Throttled rotors, one at its ESC's current limit and one below it (so the battery's sag
    sets the second one's current): the batched kernel's rotor model on (rotors, batch) arrays
    sums over each vehicle's rotors."""
    throttled = replace(CONTROLS, throttle=jnp.array([0.9, 0.1]))
    batch = _batch(STATES)
    ref = jax.jit(jax.vmap(lambda s: rollout(P, ROUGH, s, Hold(), throttled, 0.1)))(batch)
    out = passive_rollout(P, ROUGH, batch, throttled, 0.1)
    assert float(jnp.min(jnp.abs(ref.final_state.rotor_speed))) > 10.0  # both rotors spun up
    _close(out.final_state, ref.final_state, 1e-9, 1e-11)
    np.testing.assert_array_equal(out.status, ref.status)

def test_passive_rollout_health_per_vehicle():
    bad = complete_state(P, STATES[1])
    bad = type(bad)(**{**vars(bad), "velocity_b": jnp.array([jnp.nan, 0.0, 0.0])})
    batch = _batch([STATES[0], bad, STATES[2], STATES[3]])
    ref = jax.vmap(lambda s: rollout(P, CALM, s, Hold(), CONTROLS, 0.1))(batch)
    out = passive_rollout(P, CALM, batch, CONTROLS, 0.1)
    assert list(np.asarray(out.status)) == [STATUS_OK, STATUS_NONFINITE, STATUS_OK, STATUS_OK]
    np.testing.assert_array_equal(out.status, ref.status)
    np.testing.assert_array_equal(np.isnan(out.fail_time), np.isnan(ref.fail_time))


def test_passive_rollout_float32_stays_close_to_float64():
    batch = _batch(STATES)
    f32 = lambda x: to_dtype(x, jnp.float32)
    out = passive_rollout(f32(P), f32(CALM), f32(batch), f32(CONTROLS), 0.3)
    ref = passive_rollout(P, CALM, batch, CONTROLS, 0.3)
    assert out.final_state.position_e.dtype == jnp.float32
    np.testing.assert_allclose(out.final_state.position_e, ref.final_state.position_e, atol=2e-4)


def test_passive_rollout_rejects_other_models():
    with pytest.raises(ValueError, match="potential"):
        passive_rollout(load_vehicle(), CALM, _batch(STATES[:2]), zero_controls(), 0.1)


def test_passive_rollout_chunks_give_the_same_answer():
    states = STATES + [complete_state(P, s) for s in STATES[1:]]  # 7 -> pad to 8 below
    states = states + [STATES[2]]
    batch = _batch(states)
    whole = passive_rollout(P, CALM, batch, CONTROLS, 0.2, chunk=0, record=True)
    chunked = passive_rollout(P, CALM, batch, CONTROLS, 0.2, chunk=2, record=True)
    _close(chunked.final_state, whole.final_state, 1e-12, 1e-13)
    _close(chunked.states, whole.states, 1e-12, 1e-13)
    np.testing.assert_array_equal(chunked.status, whole.status)


# --------------------------------------------------------------------------- the full model's fast paths
FULL = load_vehicle(overrides={f"wings.{w}.strips": 8 for w in ("W1", "W2", "W3", "inner_left", "inner_right")})
FULL_STATES = [
    replace(complete_state(FULL, s), wing_angle=jnp.array([0.3, -0.2, 0.5]), wing_rate=jnp.array([2.0, -1.0, 0.5]),
            wagner=jnp.full(complete_state(FULL, s).wagner.shape, 0.05))
    for s in STATES
]


@pytest.mark.parametrize("env", [CALM, ROUGH], ids=["calm", "waves-current-wind"])
@pytest.mark.parametrize("overrides", [{}, {"wing_aero.model": "quasi-steady"}, {"servos.model": "ideal"},
                                       {"mount": "fixed"}], ids=["unsteady", "quasi-steady", "ideal-servos", "fixed"])
def test_full_derivative_matches_the_assembled_mass_matrix(env, overrides):
    """The 9x9 block elimination (solve_mass_blocks) and the 6x6 LDL^T give the Gauss-Jordan
    solution of the assembled mass matrix (``_general``)."""
    p = replace(FULL, **overrides) if "mount" in overrides else load_vehicle(
        overrides={**{f"wings.{w}.strips": 8 for w in ("W1", "W2", "W3", "inner_left", "inner_right")}, **overrides})
    wg = hold_controls(p, CONTROLS)
    for s in FULL_STATES:
        fast = derivative_held(p, env, s, wg, 0.3)
        general = derivative_held(p, env, s, wg, 0.3, _general=True)
        scale = float(jnp.max(jnp.abs(general.wing_rate))) + float(jnp.max(jnp.abs(general.omega_b))) + 1.0
        _close(fast, general, 1e-9, 1e-11 * scale)


def test_solve_mass_blocks_matches_linalg_solve():
    rng = np.random.default_rng(3)
    for _ in range(20):
        a = rng.normal(size=(9, 9))
        m = a @ a.T + 9 * np.eye(9)
        m[6:, 6:] = np.diag(np.diag(m[6:, 6:]))  # the hinge block is diagonal
        m = m + np.diag(np.full(9, 1e-3))
        if np.min(np.linalg.eigvalsh(m)) <= 0:
            continue
        b = rng.normal(size=9)
        x = solve_mass_blocks(jnp.asarray(m[:6, :6]), jnp.asarray(m[:6, 6:]), jnp.asarray(np.diag(m)[6:]),
                              jnp.asarray(b[:6]), jnp.asarray(b[6:]))
        np.testing.assert_allclose(x, np.linalg.solve(m, b), rtol=1e-11, atol=1e-13)
        np.testing.assert_allclose(solve_spd_ldl(jnp.asarray(m[:6, :6]), jnp.asarray(b[:6])),
                                   np.linalg.solve(m[:6, :6], b[:6]), rtol=1e-11, atol=1e-13)


def test_atan2_matches_arctan2():
    rng = np.random.default_rng(4)
    y = np.concatenate([rng.normal(size=20000) * 10.0 ** rng.integers(-8, 8, 20000), [0.0, -0.0, 1.0, -1.0, 0.0, -0.0]])
    x = np.concatenate([rng.normal(size=20000) * 10.0 ** rng.integers(-8, 8, 20000), [1.0, -1.0, 0.0, 0.0, -1.0, 1.0]])
    ref = np.arctan2(y, x)
    np.testing.assert_allclose(np.asarray(jax.jit(atan2)(jnp.asarray(y), jnp.asarray(x))), ref, rtol=5e-16, atol=5e-16)


def test_polar_lookup_matches_interp():
    """Bilinear (alpha, log10 Re) lookup against jnp.interp along alpha on each Reynolds-number row."""
    pol = FULL.wing_aero.polar
    m = pol.log10_re.shape[0]
    n = pol.table[0].shape[0] // m
    grid = pol.alpha_start + pol.alpha_step * jnp.arange(n, dtype=pol.table[0].dtype)
    rng = np.random.default_rng(5)
    alpha = jnp.asarray(np.concatenate([rng.uniform(-7.0, 7.0, 300), [-np.pi, np.pi, 0.0]]))
    re = jnp.asarray(10.0 ** rng.uniform(3.5, 6.5, alpha.shape[0]))
    got = polar_coefficients(pol, alpha, re)
    wrapped = jnp.mod(alpha - pol.alpha_start, 2 * jnp.pi) + pol.alpha_start
    rows = [[jnp.interp(wrapped, grid, pol.table[c][j * n:(j + 1) * n]) for j in range(m)] for c in range(3)]
    lr = jnp.clip(jnp.log10(re), pol.log10_re[0], pol.log10_re[-1])
    for c in range(3):
        ref = jnp.stack([jnp.interp(lr[i], pol.log10_re, jnp.stack([r[i] for r in rows[c]])) for i in range(alpha.shape[0])])
        np.testing.assert_allclose(got[c], ref, rtol=1e-12, atol=1e-13)


def test_wing_geometry_matches_rotations_per_strip():
    angle = jnp.array([0.4, -0.7, 1.1])
    wg = wing_geometry(FULL, angle, jnp.zeros(2), angle)
    w = FULL.wings
    per_strip = jnp.where(w.part == 0, angle[0], jnp.where(w.part == 1, angle[1], jnp.where(w.part == 2, angle[2], 0.0)))
    np.testing.assert_allclose(wg.normal_b, rotate_about_axis(w.normal_axis0_b, w.hinge_axis_b, per_strip), rtol=0, atol=1e-15)
    np.testing.assert_allclose(wg.center_b, w.hinge_b + rotate_about_axis(w.center0_b - w.hinge_b, w.hinge_axis_b, per_strip),
                               rtol=0, atol=1e-15)


def test_log10_matches_jnp_log10():
    x = jnp.asarray(np.concatenate([10.0 ** np.random.default_rng(6).uniform(-30, 30, 20000), [1.0, 0.5, 2.0, 10.0]]))
    np.testing.assert_allclose(np.asarray(jax.jit(log10)(x)), np.log10(np.asarray(x)), rtol=1e-15, atol=1e-15)


@dataclasses.dataclass(frozen=True)
class _Counting:
    """A controller whose state mixes an int32 counter with floats and whose commands change
    every call (for the recorded trajectory's layout)."""

    def init(self, inputs, state):
        return {"n": jnp.int32(0), "height": jnp.zeros((2,)), "flag": jnp.bool_(False)}

    def __call__(self, inputs, cs, t, state):
        n = cs["n"]
        x = n.astype(inputs.throttle.dtype)
        u = replace(inputs, throttle=inputs.throttle + 0.05 * (x % 3), wing_angle_rad=inputs.wing_angle_rad + 0.01 * x)
        new = {"n": n + 1, "height": jnp.stack([state.position_e[2], t]), "flag": n % 2 == 1}
        return new, u


def test_recorded_trajectory_is_the_stepped_states_controls_and_controller_states():
    """``rollout`` records each control step as one packed vector (``sim._pack``): unpacked, the
    rows are the states, controls and controller states of stepping the model by hand."""
    from zspuffin.sim import physics_step

    ctrl, u0, t0, sim_dt, ctrl_dt, n = _Counting(), zero_controls(), 0.25, 1e-3, 5e-3, 4
    s = complete_state(P, STATES[1])
    tr = rollout(P, CALM, s, ctrl, u0, n * ctrl_dt, sim_dt, ctrl_dt, t0)
    cs = ctrl.init(u0, s)
    for k in range(n + 1):
        np.testing.assert_allclose(tr.time[k], t0 + k * ctrl_dt, rtol=1e-15)
        for a, b in zip(jax.tree.leaves(tr.state), jax.tree.leaves(s), strict=True):
            np.testing.assert_allclose(a[k], b, rtol=1e-12, atol=1e-15)
        for a, b in zip(jax.tree.leaves(tr.ctrl_states), jax.tree.leaves(cs), strict=True):
            assert a.dtype == b.dtype
            np.testing.assert_array_equal(a[k], b)
        cs, u = ctrl(u0, cs, t0 + k * ctrl_dt, s)
        for a, b in zip(jax.tree.leaves(tr.controls), jax.tree.leaves(u), strict=True):
            np.testing.assert_allclose(a[k], b, rtol=1e-15)
        for i in range(round(ctrl_dt / sim_dt)):
            s = physics_step(P, CALM, s, u, t0 + k * ctrl_dt + i * sim_dt, sim_dt)
    assert tr.controls.throttle.shape == (n + 1, 2) and tr.ctrl_states["n"].dtype == jnp.int32


# --------------------------------------------------------------------------- batched full model
def _with_box_pod(overrides, cell_model):
    """The shipped vehicle plus a box-celled pod under the fuselage (the kernel's hull-cell terms)."""
    import copy

    from zspuffin.params import apply_overrides, read_vehicle_toml, vehicle_from_dict

    raw = apply_overrides(copy.deepcopy(read_vehicle_toml()), overrides, "<test>")
    u = lambda v, unit: {"value": v, "unit": unit, "source": "estimate"}
    raw["hull"]["pod"] = {"shape": "box", "center": u([0.05, 0.0, -0.06], "m"), "size": u([0.08, 0.04, 0.03], "m")}
    raw["hull"]["cell_model"] = cell_model
    return vehicle_from_dict(raw, "<test pod>")


def _random_states(p, n, seed):
    """States around the surface: any attitude, moving, rotors and wings turning, Wagner states set."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = rng.normal(size=4)
        s = complete_state(p, make_state(tuple(rng.normal(0.0, 0.05, 3))))
        out.append(replace(s, quat_be=jnp.asarray(q / np.linalg.norm(q)), velocity_b=jnp.asarray(rng.normal(size=3)),
                           omega_b=jnp.asarray(rng.normal(size=3)), rotor_speed=jnp.asarray(rng.uniform(-200, 900, 2)),
                           wing_angle=jnp.asarray(rng.uniform(-1.0, 1.0, 3)), wing_rate=jnp.asarray(rng.normal(0, 5, 3)),
                           wagner=jnp.asarray(rng.normal(0.0, 0.3, s.wagner.shape))))
    return jax.tree.map(lambda *xs: jnp.stack(xs), *out)


FULL_CASES = [  # every branch of the kernel: wing models, servo models, mounts, hull cells, waves
    ({}, "free", ROUGH, None),
    ({"wing_aero.model": "quasi-steady", "servos.model": "ideal"}, "free", CALM, None),
    ({"wing_aero.model": "potential"}, "fixed", ROUGH, None),
    ({"wing_aero.model": "paper-averaged", "servos.model": "ideal"}, "fixed", ROUGH, None),
    ({"wing_aero.model": "paper-averaged"}, "free", CALM, "linear"),
    ({"wing_aero.model": "potential", "servos.model": "ideal"}, "free", ROUGH, "box-exact"),
    ({"wing_aero.model": "quasi-steady", "added_mass.entry_momentum": 0.0,  # 40 strips: sums in pieces
      **{f"wings.{w}.strips": 8 for w in ("W1", "W2", "W3", "inner_left", "inner_right")}}, "free", ROUGH, None),
]


@pytest.mark.parametrize("overrides, mount, env, cells", FULL_CASES,
                         ids=["unsteady-dynamic", "quasi-ideal", "potential-dynamic-fixed", "paper-ideal-fixed",
                              "paper-dynamic-linear-cells", "potential-ideal-box-cells", "quasi-dynamic-40-strips"])
def test_batched_full_kernel_matches_derivative_held(overrides, mount, env, cells):
    from zspuffin.batch_full import full_derivative

    p = load_vehicle(overrides=overrides) if cells is None else _with_box_pod(overrides, cells)
    p = replace(p, mount=mount)
    states = _random_states(p, 5, seed=len(overrides) + 7 * (cells is not None))
    rng = np.random.default_rng(1)
    controls = Controls(jnp.asarray(rng.uniform(-1, 1, (5, 3))), jnp.asarray(rng.uniform(0, 1, (5, 2))))

    def ref(s, u):
        if p.servo_model == "ideal":  # the angles follow the commands (sim.physics_step)
            s = replace(s, wing_angle=u.wing_angle_rad, wing_rate=jnp.zeros(3))
        return derivative_held(p, env, s, hold_controls(p, u), 0.3)

    want = jax.vmap(ref)(states, controls)
    got = full_derivative(p, env, states, controls, 0.3)
    for name in vars(want):
        w, g = np.asarray(getattr(want, name)), np.asarray(getattr(got, name))
        np.testing.assert_allclose(g, w, rtol=1e-10, atol=1e-12 * (1.0 + np.abs(w).max()), err_msg=name)
    assert np.abs(np.asarray(want.wing_rate)).max() > 1.0 or p.servo_model == "ideal"  # the hinge terms are in play


def test_batched_full_rollout_with_a_cpg_matches_vmap_of_rollout_health_included():
    from zspuffin.batch import rollout_batch
    from zspuffin.control.gaits import CPGController, cpg_inputs, load_cpg_config

    p = load_vehicle()
    cfg = load_cpg_config()
    ctrl = CPGController(cfg.period_s)
    gaits = [[(0.0, "forward")], [(0.0, "forward"), (0.1, "yaw-w1")], [(0.0, "roll")], [(0.0, "pitch")],
             [(0.0, "forward")]]
    inputs = jax.tree.map(lambda *xs: jnp.stack(xs), *[cpg_inputs(cfg, g, length=2) for g in gaits])
    bad = make_state((0.0, 0.0, -0.2), (0.0, 0.0, 0.0), (float("nan"), 0.0, 0.0))
    rising = make_state((0.0, 0.0, 0.3), (0.0, 0.0, 0.0), (0.0, 0.0, 30.0))  # leaves the bounds above
    states = _batch([STATES[1], STATES[2], bad, rising, STATES[3]])
    env = replace(ROUGH, bounds_z=jnp.asarray([-1.0, 5.0]))
    ref = jax.jit(jax.vmap(lambda s, u: rollout(p, env, s, ctrl, u, 0.3, ctrl_dt=cfg.period_s, t0=0.2)))(states, inputs)
    out = rollout_batch(p, env, states, ctrl, inputs, 0.3, ctrl_dt=cfg.period_s, t0=0.2, batched_inputs=True,
                        method="soa", chunk=5)
    np.testing.assert_array_equal(np.asarray(out.status), np.asarray(ref.status))
    assert list(np.asarray(out.status)) == [STATUS_OK, STATUS_OK, STATUS_NONFINITE, 2, STATUS_OK]
    _close(out.fail_time, ref.fail_time, 1e-12, 1e-12)
    _close((out.time, out.controls, out.ctrl_states), (ref.time, ref.controls, ref.ctrl_states), 1e-9, 1e-9)
    _close((out.state, out.final_state, out.final_ctrl_state), (ref.state, ref.final_state, ref.final_ctrl_state),
           1e-8, 1e-9)
    assert float(np.abs(np.asarray(out.state.wing_angle[0])).max()) > 0.1  # the wings flapped
    ends = rollout_batch(p, env, states, ctrl, inputs, 0.3, ctrl_dt=cfg.period_s, t0=0.2, batched_inputs=True,
                         method="soa", chunk=5, record=False)
    assert ends.state is None and ends.controls is None
    _close((ends.final_state, ends.status), (out.final_state, out.status), 0, 0)


@pytest.mark.parametrize("method, chunk", [("soa", 2), ("map", 1)])
def test_rollout_batch_goes_on_from_given_controller_states(method, chunk):
    """Two runs, the second from the first's final states and controller states, end where one
    run of both durations ends; restarting the controllers instead (their init) does not."""
    from zspuffin.batch import rollout_batch
    from zspuffin.control.gaits import CPGController, cpg_inputs, load_cpg_config

    p = load_vehicle()
    cfg = load_cpg_config()
    ctrl, dt = CPGController(cfg.period_s), cfg.period_s
    gaits = [[(0.0, "forward")], [(0.0, "forward"), (0.05, "yaw-w1")], [(0.0, "roll")]]
    inputs = jax.tree.map(lambda *xs: jnp.stack(xs), *[cpg_inputs(cfg, g, length=2) for g in gaits])
    states = _batch([STATES[1], STATES[2], STATES[3]])
    run = lambda s, dur, t0, cs: rollout_batch(p, CALM, s, ctrl, inputs, dur, ctrl_dt=dt, t0=t0, batched_inputs=True,
                                               method=method, chunk=chunk, ctrl_state0=cs, record=False)
    whole = run(states, 24 * dt, 0.0, None)
    first = run(states, 11 * dt, 0.0, None)
    second = run(first.final_state, 13 * dt, 11 * dt, first.final_ctrl_state)
    _close((second.final_state, second.final_ctrl_state), (whole.final_state, whole.final_ctrl_state), 1e-9, 1e-9)
    restarted = run(first.final_state, 13 * dt, 11 * dt, None)
    assert np.abs(np.asarray(restarted.final_state.wing_angle - whole.final_state.wing_angle)).max() > 1e-3
    with pytest.raises(ValueError, match="ctrl_state0"):
        run(states, 2 * dt, 0.0, jax.tree.map(lambda a: a[:2], first.final_ctrl_state))


@dataclasses.dataclass(frozen=True)
class _Counter:
    """A controller whose init gives a weakly typed number; its steps mix in the state, so the
    scan carry takes the run's dtype (float32 in a float32 run)."""

    def init(self, inputs, state):
        return {"n": jnp.asarray(0.0)}

    def __call__(self, inputs, cs, t, state):
        return {"n": cs["n"] + 1.0 + 0.0 * state.position_e[0]}, inputs


def test_a_weakly_typed_controller_state_goes_on_in_float32():
    from zspuffin.sim import rollout

    p, env = to_dtype(load_vehicle(), jnp.float32), to_dtype(CALM, jnp.float32)
    s, u = to_dtype(STATES[1], jnp.float32), to_dtype(zero_controls(), jnp.float32)
    first = rollout(p, env, s, _Counter(), u, 0.03)
    assert first.final_ctrl_state["n"].dtype == jnp.float32
    again = rollout(p, env, first.final_state, _Counter(), u, 0.02, ctrl_state0=first.final_ctrl_state)
    assert float(again.final_ctrl_state["n"]) == 5.0


@pytest.mark.parametrize("method", ["soa", "map"])
def test_given_controller_states_must_match_the_controllers_own(method):
    """A ctrl_state0 of another structure, shape or dtype than controller.init's is a ValueError
    naming the leaf (not a scan-carry error from inside JAX), for one vehicle and for batches."""
    from zspuffin.batch import rollout_batch
    from zspuffin.control.gaits import CPGController, cpg_inputs, load_cpg_config
    from zspuffin.sim import rollout

    p = load_vehicle()
    cfg = load_cpg_config()
    ctrl, dt = CPGController(cfg.period_s), cfg.period_s
    inputs = cpg_inputs(cfg, [(0.0, "forward")], length=2)
    one = rollout(p, CALM, STATES[1], ctrl, inputs, 2 * dt, ctrl_dt=dt)
    cs = jax.tree.map(lambda a: a[-1], one.ctrl_states)
    again = rollout(p, CALM, jax.tree.map(lambda a: a[-1], one.state), ctrl, inputs, dt, ctrl_dt=dt, ctrl_state0=cs)
    assert int(again.status) == 0
    wrong = {"structure": (cs.phase_rad, cs.amplitude_rad),
             "shape": dataclasses.replace(cs, amplitude_rad=cs.amplitude_rad[:2]),
             "dtype": dataclasses.replace(cs, offset_rad=cs.offset_rad.astype(jnp.float32))}
    for what, bad in wrong.items():
        with pytest.raises(ValueError, match=r"ctrl_state0.*CPGController\.init" if what == "structure"
                           else r"ctrl_state0.*(amplitude_rad|offset_rad).*CPGController\.init gives shape"):
            rollout(p, CALM, STATES[1], ctrl, inputs, dt, ctrl_dt=dt, ctrl_state0=bad)
    states = _batch([STATES[1], STATES[2]])
    two = lambda c: jax.tree.map(lambda a: jnp.stack([a, a]), c)
    ok = rollout_batch(p, CALM, states, ctrl, inputs, dt, ctrl_dt=dt, method=method, ctrl_state0=two(cs), record=False)
    assert np.all(np.asarray(ok.status) == 0)
    for what, bad in wrong.items():
        with pytest.raises(ValueError, match="ctrl_state0"):
            rollout_batch(p, CALM, states, ctrl, inputs, dt, ctrl_dt=dt, method=method, ctrl_state0=two(bad),
                          record=False)


def test_batched_full_rollout_in_chunks_and_float32():
    from zspuffin.batch import rollout_batch

    p = load_vehicle()
    states = _batch(STATES)
    u = Controls(jnp.array([0.3, -0.2, 0.5]), jnp.array([0.6, 0.5]))
    whole = rollout_batch(p, CALM, states, Hold(), u, 0.2, method="soa", chunk=4)
    chunked = rollout_batch(p, CALM, states, Hold(), u, 0.2, method="soa", chunk=2)
    _close(chunked, whole, 1e-12, 1e-14)  # (round-off: the two compile to different vector code)
    padded = rollout_batch(p, CALM, states, Hold(), u, 0.2, method="soa", chunk=3)  # 4 -> 2 chunks of 3
    assert padded.status.shape == (4,)
    _close(padded, whole, 1e-12, 1e-14)
    ref = rollout_batch(p, CALM, states, Hold(), u, 0.2, method="map")
    _close(whole, ref, 1e-9, 1e-9)
    lo = rollout_batch(to_dtype(p, jnp.float32), to_dtype(CALM, jnp.float32), to_dtype(states, jnp.float32), Hold(),
                       to_dtype(u, jnp.float32), 0.2, method="soa", record=False)
    assert lo.final_state.velocity_b.dtype == jnp.float32
    _close(lo.final_state, whole.final_state, 2e-3, 2e-3)
    ideal = load_vehicle(overrides={"servos.model": "ideal"})  # the wing angles follow the commands
    _close(rollout_batch(ideal, ROUGH, states, Hold(), u, 0.1, method="soa"),
           rollout_batch(ideal, ROUGH, states, Hold(), u, 0.1, method="map"), 1e-9, 1e-9)
    with pytest.raises(ValueError, match="method"):
        rollout_batch(p, CALM, states, Hold(), u, 0.2, method="fast")


def test_xla_tuning_setting_is_checked_and_full_single_adds_the_llvm_option():
    import subprocess
    import sys

    from zspuffin.sim import LLVM_FULL_SINGLE_JAX_0_10, cpu_has_avx512

    show = "import os, zspuffin; print(os.environ.get('XLA_FLAGS', ''))"
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    bad = subprocess.run([sys.executable, "-c", show], env=dict(env, ZSPUFFIN_XLA_TUNING="fast"), capture_output=True,
                         text=True)
    assert bad.returncode != 0 and "ZSPUFFIN_XLA_TUNING must be one of 0, 1, full-single (got 'fast')" in bad.stderr
    flags = {v: subprocess.run([sys.executable, "-c", show], env=dict(env, ZSPUFFIN_XLA_TUNING=v), capture_output=True,
                               text=True, check=True).stdout for v in ("0", "1", "full-single")}
    assert flags["0"].strip() == ""
    assert "xla_cpu_small_while_loop_byte_threshold" in flags["1"] and LLVM_FULL_SINGLE_JAX_0_10 not in flags["1"]
    expected = jax.__version__.startswith("0.10.") and cpu_has_avx512()
    assert (LLVM_FULL_SINGLE_JAX_0_10 in flags["full-single"]) == expected
