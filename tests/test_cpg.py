"""CPG (paper Eqs. 14-17) and gaits (Table II): against closed forms, float32 against float64,
the documented float32 sequence against the JAX step, and the continuity of gait switches."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zspuffin import scenarios
from zspuffin.control.cpg import Gait, biases_from_phases, cpg_output, step_change_bounds
from zspuffin.control.gaits import (ControllerFileError, CPGController, CPGInputs, GaitSchedule, continuity_metrics,
                                    cpg_inputs, load_cpg_config, make_schedule, run_cpg)
from zspuffin.environment import make_environment
from zspuffin.vehicle.loader import load_vehicle
from zspuffin.app.runner import ConfigError, run_scenario
from zspuffin.sim import rollout
from zspuffin.core.types import make_state, replace

CFG = load_cpg_config()
C100 = CPGController(CFG.period_s)
W = float(CFG.coupling_rad_s[0, 1])
N = 300  # steps of the one-gait runs (one compilation serves them all)


def custom_inputs(phase=(0.0, 0.0, 0.0), omega=(15.0, 15.0, 15.0), amplitude=(0.5, 0.5, 0.5), offset=(0.0, 0.0, 0.0),
                  coupling=None, dtype=jnp.float64):
    """One-gait inputs with the shipped gains and the given commands."""
    inp = cpg_inputs(CFG, [(0.0, "forward")], dtype)
    a = lambda x: jnp.asarray(x, dtype)
    gait = Gait(a(omega), a(amplitude), a(offset), biases_from_phases(a(phase)))
    params = replace(inp.params, gait=gait)
    if coupling is not None:
        params = replace(params, coupling_rad_s=a(coupling))
    return CPGInputs(params, GaitSchedule(a([0.0]), jax.tree.map(lambda x: x[None], gait)), inp.neutral_rad)


def wrapped(a):
    return np.angle(np.exp(1j * np.asarray(a)))


# --------------------------------------------------------------------------- Eq. 14
def test_phases_lock_to_the_commanded_biases_at_the_rate_of_the_coupling_laplacian():
    psi = np.array([0.0, 2.0, -1.3])  # desired phases relative to W1
    inp = custom_inputs(phase=psi)
    cs0 = replace(C100.init(inp, None), phase_rad=jnp.asarray([0.3, -2.5, 1.9]))  # far from the lock
    _, st, _, _ = run_cpg(C100, inp, N, cs0=cs0)
    phi = np.asarray(st.phase_rad)
    err = wrapped(phi[:, None, :] - phi[:, :, None] - biases_from_phases(psi)[None])  # (phi_j - phi_i) - phi_ij
    assert np.abs(err[-1]).max() < 1e-10
    # once locked, all turn at the commanded 2 pi f
    rate = wrapped(np.diff(phi[-2:], axis=0))[0] / CFG.period_s
    np.testing.assert_allclose(rate, 15.0, rtol=1e-9)
    # near the lock, errors decay as exp(-3 w t): the nonzero eigenvalue of the all-to-all
    # Laplacian of equal weights w (RK4's own factor at 3 w dt = 0.3 is within 1e-4 of it)
    cs1 = replace(C100.init(inp, None), phase_rad=jnp.asarray(psi + np.array([1e-3, -4e-4, 0.0])))
    _, st, _, _ = run_cpg(C100, inp, N, cs0=cs1)
    phi = np.asarray(st.phase_rad)[:30]
    e = np.abs(wrapped(phi[:, 1] - phi[:, 0] - (psi[1] - psi[0])))
    slope = np.polyfit(np.arange(len(e)) * CFG.period_s, np.log(e), 1)[0]
    assert slope == pytest.approx(-3 * W, rel=1e-3)


def test_unequal_frequencies_lock_with_the_closed_form_phase_lag():
    # two oscillators coupled by w, the third alone: e = phi_2 - phi_1 - phi_12 obeys
    # e' = (omega_2 - omega_1) - 2 w sin(e), which locks at sin(e) = (omega_2 - omega_1) / (2 w)
    w = 6.0
    coupling = [[0.0, w, 0.0], [w, 0.0, 0.0], [0.0, 0.0, 0.0]]
    inp = custom_inputs(phase=(0.0, 0.7, 0.0), omega=(14.0, 17.0, 11.0), coupling=coupling)
    _, st, _, _ = run_cpg(C100, inp, N)
    phi = np.asarray(st.phase_rad)
    assert wrapped(phi[-1, 1] - phi[-1, 0] - 0.7) == pytest.approx(math.asin(3.0 / (2 * w)), abs=1e-9)
    rates = wrapped(np.diff(phi[-2:], axis=0))[0] / CFG.period_s
    np.testing.assert_allclose(rates[:2], 15.5, rtol=1e-9)  # the mean of 14 and 17
    assert rates[2] == pytest.approx(11.0, rel=1e-12)


# --------------------------------------------------------------------------- Eqs. 15, 16
def test_amplitude_and_offset_follow_the_critically_damped_closed_form():
    # e = r - R obeys e'' + a e' + (a/2)^2 e = 0: a double root at -a/2, so
    # e(t) = (e0 + (v0 + a e0 / 2) t) exp(-a t / 2); the same for x - X with a_x
    R, X = np.array([0.5, 0.2, 0.8]), np.array([1.2, -0.4, 0.0])
    inp = custom_inputs(amplitude=R, offset=X)
    r0, v0 = np.array([0.1, 0.6, 0.8]), np.array([0.3, -2.0, 0.0])
    x0, u0 = np.array([0.0, 0.1, -0.5]), np.array([1.0, 0.0, 4.0])
    cs0 = replace(C100.init(inp, None), amplitude_rad=jnp.asarray(r0), amplitude_rate=jnp.asarray(v0),
                  offset_rad=jnp.asarray(x0), offset_rate=jnp.asarray(u0))
    t, st, _, _ = run_cpg(C100, inp, N, cs0=cs0)
    t = np.asarray(t)[:, None]

    def closed(a, target, y0, y1):
        e0 = y0 - target
        c2 = y1 + 0.5 * a * e0
        decay = np.exp(-0.5 * a * t)
        return target + (e0 + c2 * t) * decay, (c2 - 0.5 * a * (e0 + c2 * t)) * decay

    for a, target, y0, y1, got, got_rate in ((CFG.a_r, R, r0, v0, st.amplitude_rad, st.amplitude_rate),
                                             (CFG.a_x, X, x0, u0, st.offset_rad, st.offset_rate)):
        y, yd = closed(a, target, y0, y1)
        np.testing.assert_allclose(np.asarray(got), y, atol=2e-7)
        np.testing.assert_allclose(np.asarray(got_rate), yd, atol=2e-6)
    # from rest, no overshoot: the step response approaches the target from one side only
    _, st, _, _ = run_cpg(C100, inp, N)
    assert np.all(np.asarray(st.amplitude_rad) <= R + 1e-12)
    assert np.all(np.asarray(st.offset_rad) * np.sign(X) <= np.abs(X) + 1e-12)


# --------------------------------------------------------------------------- float32
def long_schedule(seed=1, duration=60.0):
    rng = np.random.default_rng(seed)
    names, t, sw = list(CFG.gaits), 0.0, [(0.0, "forward")]
    while True:
        t = round(t + rng.uniform(0.3, 2.5), 2)  # on the 10 ms grid: the lookup is exact in both dtypes
        if t >= duration:
            return sw
        sw.append((t, names[rng.integers(len(names))]))


def test_float32_agrees_with_float64_over_60_s_of_switching():
    sw = long_schedule()
    out = {}
    for dtype in (jnp.float32, jnp.float64):
        _, st, theta, theta_dot = run_cpg(C100, cpg_inputs(CFG, sw, dtype), 6000)
        assert theta.dtype == dtype and st.phase_rad.dtype == dtype
        out[dtype] = np.asarray(theta, np.float64), np.asarray(theta_dot, np.float64)
    assert np.abs(out[jnp.float32][0] - out[jnp.float64][0]).max() < 1e-4  # measured 1.4e-5
    assert np.abs(out[jnp.float32][1] - out[jnp.float64][1]).max() < 2e-3  # rad/s, measured 3e-4


def reference_run_f32(cfg, switches, n_steps):
    """NumPy float32 copy of the sequence documented in cpg_step (what a C99 port computes)."""
    f = np.float32
    dt, hi = f(cfg.period_s), f(2 * math.pi)
    lo, half = f((2 * math.pi - float(hi)) + 2.4492935982947064e-16), f(0.5) * hi
    w = cfg.coupling_rad_s.astype(f)
    a_r, a_x, a_c = f(cfg.a_r), f(cfg.a_x), f(cfg.a_c)
    starts = np.array([t for t, _ in switches], f)
    gaits = [jax.tree.map(lambda a: np.asarray(a, f), cfg.gait(n)) for _, n in switches]
    g = gaits[0]
    phase, carry = g.bias_rad[0].copy(), np.zeros(3, f)
    phase, carry = np.where(phase >= half, phase - hi, phase), np.where(phase >= half, carry + lo, carry)
    y = [np.zeros(3, f) for _ in range(5)] + [g.omega_rad_s.copy(), g.bias_rad.copy()]  # d, r, r', x, x', omega, b

    def deriv(g, base, d, r, rd, x, xd, om, b):
        p = base + d
        t = w * np.sin((p[None, :] - p[:, None]) - b)
        return [om + ((t[:, 0] + t[:, 1]) + t[:, 2]), rd, a_r * ((a_r * f(0.25)) * (g.amplitude_rad - r) - rd),
                xd, a_x * ((a_x * f(0.25)) * (g.offset_rad - x) - xd), a_c * (g.omega_rad_s - om), a_c * (g.bias_rad - b)]

    thetas = []
    for k in range(n_steps + 1):
        thetas.append(y[3] + y[1] * np.cos(phase))
        t = f(k) * dt
        g = gaits[int(np.sum(starts <= t + f(0.5) * dt)) - 1]
        y[0] = np.zeros(3, f)
        acc = None
        k_prev = None
        for c, b in ((f(0.0), f(1 / 6)), (f(0.5), f(2 / 6)), (f(0.5), f(2 / 6)), (f(1.0), f(1 / 6))):
            stage = y if k_prev is None else [yi + (c * dt) * ki for yi, ki in zip(y, k_prev)]
            k_prev = deriv(g, phase, *stage)
            acc = [b * ki for ki in k_prev] if acc is None else [ai + b * ki for ai, ki in zip(acc, k_prev)]
        y = [yi + dt * ai for yi, ai in zip(y, acc)]
        u = y[0] - carry
        s = phase + u
        carry = (s - phase) - u
        up, down = s >= half, s < -half
        phase = np.where(up, s - hi, np.where(down, s + hi, s))
        carry = np.where(up, carry + lo, np.where(down, carry - lo, carry))
    return np.array(thetas)


def test_the_documented_float32_sequence_reproduces_the_jax_float32_step_over_60_s():
    sw = long_schedule()
    ref = reference_run_f32(CFG, sw, 6000)
    _, _, theta, _ = run_cpg(C100, cpg_inputs(CFG, sw, jnp.float32), 6000)
    assert ref.dtype == np.float32
    assert np.abs(np.asarray(theta) - ref).max() < 1e-5


# --------------------------------------------------------------------------- gaits and switches
def test_gait_presets_are_the_relations_of_table_ii():
    g = {n: jax.tree.map(np.asarray, CFG.gait(n)) for n in CFG.gaits}
    assert set(g) == {"forward", "forward-antiphase", "roll", "pitch", "yaw-w1", "yaw-w2"}
    for gait in g.values():  # the flapping tests: 2 pi f_i = 15 rad/s, R_i = 0.5 rad
        np.testing.assert_array_equal(gait.omega_rad_s, 15.0)
        np.testing.assert_array_equal(gait.amplitude_rad, 0.5)
    X = {n: gait.offset_rad for n, gait in g.items()}
    phase_of = lambda n: g[n].bias_rad[0]  # phi_1j: phase of j relative to W1
    np.testing.assert_array_equal(X["forward"], 0.0)
    np.testing.assert_array_equal(phase_of("forward"), 0.0)
    np.testing.assert_array_equal(X["forward-antiphase"], 0.0)
    np.testing.assert_allclose(phase_of("forward-antiphase"), [0.0, 0.0, math.pi])
    r = X["roll"]
    assert r[0] == -r[1] and r[0] != 0 and r[2] == 0
    p = X["pitch"]
    assert p[0] == p[1] == -p[2] and p[0] != 0
    np.testing.assert_allclose(X["yaw-w1"], [math.pi / 2, 0, 0])
    np.testing.assert_allclose(X["yaw-w2"], [0, math.pi / 2, 0])


def test_every_gait_switch_of_cpg_transitions_is_continuous_within_the_gain_bounds():
    sc = scenarios.get("cpg-transitions")
    inp = sc.inputs(None)
    n = round(sc.duration_s / C100.period_s)
    t, states, theta, theta_dot = run_cpg(sc.controller, inp, n)
    m = continuity_metrics(sc.controller, inp, t, theta, theta_dot)
    assert len(m["switch_times_s"]) == len(scenarios.CPG_TRANSITIONS) - 1
    assert 0 < m["max_theta_jump_rad"] <= m["theta_jump_bound_rad"]
    assert 0 < m["max_theta_rate_jump_rad_s"] <= m["theta_rate_jump_bound_rad_s"]
    assert max(m["switch_theta_jump_rad"]) <= m["theta_jump_bound_rad"]
    assert max(m["switch_theta_rate_jump_rad_s"]) <= m["theta_rate_jump_bound_rad_s"]
    # the bounds are not vacuous: a sine generator switched to W3 in anti-phase jumps by 2 R
    assert 2 * 0.5 > m["theta_jump_bound_rad"]
    # the anti-phase switches reach the commanded pattern (no hang at the unstable equilibrium)
    phi = np.asarray(states.phase_rad)[399]  # at 3.99 s
    assert abs(wrapped(phi[2] - phi[0] - math.pi)) < 1e-3


def switch_run(period):
    """A switch at 1 s that changes 2 pi f and the biases: (largest per-step change of theta' from
    one step before the switch to 50 ms after it, the CPG state at the switch)."""
    a = custom_inputs(phase=(0.0, 0.0, 0.0), omega=(15.0, 15.0, 15.0))
    b = custom_inputs(phase=(0.0, math.pi / 2, -math.pi / 2), omega=(22.0, 22.0, 22.0))
    gaits = jax.tree.map(lambda x, y: jnp.concatenate([x, y]), a.schedule.gaits, b.schedule.gaits)
    inp = replace(a, schedule=GaitSchedule(jnp.asarray([0.0, 1.0]), gaits))
    i = round(1.0 / period)
    _, st, _, theta_dot = run_cpg(CPGController(period), inp, i + round(0.05 / period))
    return np.abs(np.diff(np.asarray(theta_dot)[i - 1:], axis=0)).max(), jax.tree.map(lambda x: x[i], st), b


def test_theta_rate_across_a_switch_changes_by_order_dt():
    # continuous theta': the change over one step shrinks with the step; a jump would not
    (coarse, at_switch, b), (fine, _, _) = switch_run(0.01), switch_run(0.0025)
    assert fine < 0.3 * coarse
    # the paper's Eq. 14 with its commands stepped jumps, at any rate, by several of these steps
    stepped = replace(at_switch, omega_rad_s=b.params.gait.omega_rad_s, bias_rad=b.params.gait.bias_rad)
    jump = np.abs(cpg_output(b.params, stepped)[1] - cpg_output(b.params, at_switch)[1]).max()
    assert jump > 3 * fine


def test_any_switch_between_any_two_gaits_at_any_moment_stays_within_the_bounds():
    names = list(CFG.gaits)
    pairs = [(a, b) for a in names for b in names if a != b]
    times = np.random.default_rng(3).uniform(0.5, 1.5, len(pairs)).round(2)
    batch = [cpg_inputs(CFG, [(0.0, a), (float(t), b)]) for (a, b), t in zip(pairs, times)]
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *batch)
    _, _, theta, theta_dot = jax.vmap(lambda inp: run_cpg(C100, inp, 300))(stacked)
    every = cpg_inputs(CFG, [(float(k), n) for k, n in enumerate(names)])
    bounds = step_change_bounds(every.params, every.schedule.gaits, C100.init(every, None), C100.period_s)
    assert np.abs(np.diff(np.asarray(theta), axis=1)).max() <= bounds["theta_rad"]
    assert np.abs(np.diff(np.asarray(theta_dot), axis=1)).max() <= bounds["theta_rate_rad_s"]


def test_step_change_bounds_hold_for_the_exact_flow_and_are_not_loose_by_orders():
    # the bound on |theta'| (its sup, not per step) against a finely integrated worst case:
    # the largest offset swing of the presets (yaw-w1 <-> yaw-w2 at W1) on top of flapping
    sw = [(0.0, "yaw-w2"), (1.0, "yaw-w1"), (1.6, "yaw-w2"), (2.2, "forward-antiphase")]
    inp = cpg_inputs(CFG, sw)
    c = CPGController(0.001)
    _, _, _, theta_dot = run_cpg(c, inp, 3000)
    b = step_change_bounds(inp.params, inp.schedule.gaits, c.init(inp, None), 1.0)
    peak = np.abs(np.asarray(theta_dot)).max()
    assert 0.25 * b["theta_rate_max_rad_s"] < peak <= b["theta_rate_max_rad_s"]


# --------------------------------------------------------------------------- controller
def test_controller_commands_neutral_plus_theta():
    inp = replace(cpg_inputs(CFG, [(0.0, "forward")]), neutral_rad=jnp.asarray([0.1, -0.2, 0.3]))
    cs = replace(C100.init(inp, None), amplitude_rad=jnp.asarray([0.5, 0.4, 0.3]))
    vehicle = make_state()  # rotors: 2
    new, u = jax.jit(C100)(inp, cs, 0.0, vehicle)
    theta, _ = cpg_output(inp.params, cs)
    np.testing.assert_allclose(u.wing_angle_rad, np.array([0.1, -0.2, 0.3]) + np.asarray(theta), rtol=1e-15)
    np.testing.assert_array_equal(u.throttle, np.zeros(2))
    _, states, _, _ = run_cpg(C100, inp, N, cs0=cs)
    np.testing.assert_allclose(new.phase_rad, states.phase_rad[1], rtol=1e-15)
    np.testing.assert_allclose(new.amplitude_rad, states.amplitude_rad[1], rtol=1e-15)


def test_scenario_rollout_records_the_cpg_and_applies_it_and_refuses_another_rate():
    res = run_scenario("cpg-transitions", duration=1.0)
    assert res.status == 0 and len(res.time) == 101
    inp = scenarios.get("cpg-transitions").inputs(None)
    _, _, theta, _ = run_cpg(C100, inp, 100)
    np.testing.assert_allclose(res.report.columns["cpg_theta_1_rad"], np.asarray(theta)[:, 0], atol=1e-12)
    # row k of the controls is what was applied from time k on: neutral (0) + theta_k, last row too
    np.testing.assert_allclose(res.controls.wing_angle_rad, np.asarray(theta), atol=1e-12)
    assert res.metrics["max_theta_jump_rad"] <= res.metrics["theta_jump_bound_rad"]
    p, env = load_vehicle(), make_environment()
    with pytest.raises(ValueError, match="ctrl_dt must be 0.01 s"):
        rollout(p, env, scenarios.level_state(p, 0.0), C100, inp, 0.1, ctrl_dt=0.02)
    with pytest.raises(ConfigError, match="CPG controller runs at 100 Hz"):
        run_scenario("cpg-transitions", duration=1.0, overrides=["sim.ctrl_dt=0.005"])


# --------------------------------------------------------------------------- controller file
def edited(tmp_path, old, new):
    text = CFG_TEXT.replace(old, new, 1)
    assert text != CFG_TEXT
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


CFG_TEXT = open(CFG.file).read()


@pytest.mark.parametrize("old,new,field,reason", [
    ('rate = {value = 100.0, unit = "Hz"', 'rate = {value = 100.0, unit = "1/s"', "controller.rate", "unit '1/s'"),
    ('a_x = {value = 10.0', 'a_x = {value = -10.0', "gains.a_x", "must be > 0"),
    ("[[0.0, 10.0, 10.0], [10.0, 0.0,", "[[1.0, 10.0, 10.0], [10.0, 0.0,", "gains.coupling", "diagonal"),
    ('offset = {value = [0.0, 0.0, 0.0], unit = "rad", source = "paper", note = "Table II: X_i = 0"}\nphase',
     'offset = {value = [0.0, 0.0], unit = "rad", source = "paper"}\nphase', "gaits.forward.offset", "shape"),
    ('source = "estimate", note = "Table II gives no phases for roll', 'source = "guess", note = "', "gaits.roll.phase", "source"),
    ('[gaits.pitch]\n', '[gaits.pitch]\nspeed = 3\n', "gaits.pitch.speed", "unknown key"),
    ('[meta]\n', '[meta\n', "(syntax)", "not valid TOML"),
    ('rate = {value = 100.0,', 'rate = {value = 10.0,', "controller.rate", "too slow"),
])
def test_a_broken_controller_file_names_the_file_and_the_field(tmp_path, old, new, field, reason):
    path = edited(tmp_path, old, new)
    with pytest.raises(ControllerFileError) as e:
        load_cpg_config(path)
    assert str(path) in str(e.value) and field in str(e.value) and reason in str(e.value)


def test_unknown_gait_and_bad_schedules_are_clear_errors(tmp_path):
    with pytest.raises(ControllerFileError, match=r"zs_puffin_cpg.toml: gaits.swim: no such gait; known: forward"):
        make_schedule(CFG, [(0.0, "forward"), (1.0, "swim")])
    with pytest.raises(ValueError, match="increasing"):
        make_schedule(CFG, [(0.0, "forward"), (0.0, "roll")])
    with pytest.raises(ControllerFileError, match="cannot be read"):
        load_cpg_config(tmp_path / "none.toml")


def test_a_padded_schedule_commands_the_same_gaits():
    from zspuffin.control.gaits import SCHEDULE_PAD_START_S, load_cpg_config, make_schedule

    cfg = load_cpg_config()
    switches = [(0.0, "forward"), (2.0, "yaw-w1")]
    plain, padded = make_schedule(cfg, switches), make_schedule(cfg, switches, length=8)
    assert padded.start_time_s.shape == (8,) and float(padded.start_time_s[2]) == SCHEDULE_PAD_START_S
    for t in (0.0, 1.99, 2.0, 50.0, 1e6):
        a, b = plain.gait_at(t, 0.005), padded.gait_at(t, 0.005)
        assert all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))
    with pytest.raises(ValueError, match="cannot pad"):
        make_schedule(cfg, switches, length=1)
