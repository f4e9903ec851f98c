"""The rollout engine's machinery: batches, chunks, devices, health, recording, controller states,
float32 and the JAX settings.

The physics is the same on both sides of every comparison here; what is checked is what the
engine does around it, which does not depend on the model (so the checks run the passive model,
potential flow with ideal servos, and the shipped one):

* ``rollout_batch`` (the vehicles side by side, method "soa", in chunks of several sizes, padded
  or not, recorded or ends only; method "map" with per-vehicle parameters and inputs) against a
  Python loop of single-vehicle ``rollout``: equal to round-off, health per vehicle included;
* health: the status codes and failure times of vehicles that start non-finite or outside the
  world, or leave it during the run, against when that happens;
* the recorded trajectory (one packed vector per control step, ``sim.engine._pack``) against
  stepping the model by hand (``sim.step``) with the controller called by hand;
* a run continued from its final states and controller states (``ctrl_state0``) against one run
  of both durations, and wrong controller states against the ValueError naming them;
* float32 runs against float64 runs (close, and float32 throughout);
* determinism: reruns bit-identical, and a vehicle's result, bit for bit, independent of the other
  vehicles in its batch (their order and who they are);
* a batch split over two CPU devices against the same batch on one (tests/conftest.py gives JAX
  two CPU devices before its first computation);
* ``zspuffin.configure()``'s XLA flags against what each ``ZSPUFFIN_XLA_TUNING`` value promises.

Durations are short and the (params, environment, duration, controller) combinations are shared
between tests, so that compiled functions are reused.
"""

import dataclasses
import functools
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zspuffin.control.gaits import CPGController, cpg_inputs, load_cpg_config
from zspuffin.core.types import (
    Controls,
    complete_state,
    make_state,
    replace,
    zero_controls,
)
from zspuffin.environment import make_environment, regular_wave
from zspuffin.sim import (
    STATUS_NONFINITE,
    STATUS_OK,
    STATUS_OUT_OF_BOUNDS,
    Hold,
    rollout,
    rollout_batch,
    step,
    to_dtype,
)
from zspuffin.vehicle.loader import load_vehicle

MODELS = {"passive": load_vehicle(overrides={"wing_aero.model": "potential", "servos.model": "ideal"}),
          "full": load_vehicle()}
PASSIVE, FULL = MODELS["passive"], MODELS["full"]
# waves, current and wind; the world ends 3 m up (a vehicle leaves it during the run)
ENV = make_environment(waves=regular_wave(0.2, 2.0, direction_rad=0.4), current_e=(0.3, 0.1, 0.0),
                       wind_e=(2.0, -1.0, 0.0), bounds_z=(-1.0, 3.0))
U = Controls(wing_angle_rad=jnp.array([0.2, -0.1, 0.3]), throttle=jnp.array([0.9, 0.1]))  # one rotor at its limit
T0, DURATION = 0.5, 0.2
NAN = float("nan")
# in the air, crossing the surface (tilted, moving, rotors turning), submerged, dropping in,
# non-finite from the start, leaving the world above
STATES = [
    make_state((0.0, 0.0, 0.6)),
    make_state((0.0, 0.0, 0.02), (0.1, 0.2, 0.3), (0.3, 0.1, -0.5), (0.2, -0.3, 0.4), rotor_speed=(50.0, -20.0)),
    make_state((1.0, -2.0, -0.3), (0.5, -0.2, 0.0), (1.0, 0.0, 0.2), (0.0, 0.5, -0.1)),
    make_state((0.0, 0.0, 0.1), (0.0, 0.3, 0.0), (0.5, 0.0, -1.5)),
    make_state((0.0, 0.0, -0.2), velocity_b=(NAN, 0.0, 0.0)),
    make_state((0.0, 0.0, 0.3), velocity_b=(0.0, 0.0, 30.0)),
]
STATUS = [STATUS_OK] * 4 + [STATUS_NONFINITE, STATUS_OUT_OF_BOUNDS]


def stack(items):
    """A batch from a list of pytrees (leading axis)."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *items)


def at(tree, i):
    return jax.tree.map(lambda a: a[i], tree)


def _close(a, b, rtol, atol):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol)


def _states(model):
    """STATES completed for the model; with dynamic servos the wings start moved and moving and
    the Wagner states set (so that those states are integrated, not constant zeros)."""
    p = MODELS[model]
    out = [complete_state(p, s) for s in STATES]
    if p.servo_model != "ideal":
        out = [replace(s, wing_angle=jnp.array([0.3, -0.2, 0.5]), wing_rate=jnp.array([2.0, -1.0, 0.5]),
                       wagner=jnp.full(s.wagner.shape, 0.05)) for s in out]
    return out


@functools.cache
def _loop(model):
    """The reference: one ``rollout`` per vehicle, stacked."""
    return stack([rollout(MODELS[model], ENV, s, Hold(), U, DURATION, t0=T0) for s in _states(model)])


def _batch(model, **kw):
    return rollout_batch(MODELS[model], ENV, stack(_states(model)), Hold(), U, DURATION, t0=T0, method="soa", **kw)


# --------------------------------------------------------------------------- batches equal a loop
@pytest.mark.parametrize("model", ["passive", "full"])
def test_rollout_batch_in_chunks_equals_a_loop_of_rollout_health_included(model):
    ref = _loop(model)
    assert list(np.asarray(ref.status)) == STATUS
    out = _batch(model)  # the default chunk: the whole batch in one on each of the two devices
    _close(out, ref, 1e-10, 1e-12)
    ends = _batch(model, chunk=2, record=False)  # chunks of 2 (padded from 6 to 8 vehicles), the ends only
    assert ends.time is None and ends.state is None and ends.controls is None and ends.ctrl_states is None
    _close((ends.final_state, ends.final_ctrl_state, ends.status, ends.fail_time),
           (ref.final_state, ref.final_ctrl_state, ref.status, ref.fail_time), 1e-10, 1e-12)
    # the comparison is of six different runs, which did move
    np.testing.assert_allclose(ref.time[0], T0 + 0.01 * np.arange(21), rtol=1e-15)
    pos = np.asarray(ref.final_state.position_e[:4])
    assert np.min([np.abs(pos[i] - pos[j]).max() for i in range(4) for j in range(i)]) > 1e-2
    assert np.abs(pos - np.asarray(ref.state.position_e[:4, 0])).max() > 1e-2
    assert float(jnp.min(jnp.abs(ref.final_state.rotor_speed[:4]))) > 10.0  # both rotors spun up
    if model == "full":
        assert np.abs(np.asarray(ref.state.wing_rate[:4])).max() > 1.0  # the hinges moved


@pytest.mark.parametrize("model", ["passive", "full"])
def test_a_float32_batch_stays_float32_and_close_to_float64(model):
    f32 = lambda x: to_dtype(x, jnp.float32)
    lo = rollout_batch(f32(MODELS[model]), f32(ENV), f32(stack(_states(model))), Hold(), f32(U), DURATION, t0=T0,
                       method="soa", chunk=2, record=False)
    ref = _loop(model)
    for a in jax.tree.leaves((lo.final_state, lo.fail_time)):
        assert a.dtype == jnp.float32
    np.testing.assert_array_equal(lo.status, ref.status)
    np.testing.assert_allclose(lo.fail_time, ref.fail_time, atol=1e-6)
    np.testing.assert_allclose(lo.final_state.position_e, ref.final_state.position_e, atol=2e-4)
    np.testing.assert_allclose(lo.final_state.velocity_b, ref.final_state.velocity_b, atol=2e-3)


def test_rollout_batch_over_parameters_and_inputs_equals_a_loop():
    """Method "map" (the default with per-vehicle parameters) in chunks of 2 (a vmapped chunk of
    two vehicles, then the third): each vehicle runs with its own mass, inputs and state."""
    params = [replace(FULL, mass=jnp.asarray(m, FULL.mass.dtype)) for m in (1.4, 1.61, 1.8)]  # (as typed as FULL's)
    inputs = [replace(U, wing_angle_rad=U.wing_angle_rad + 0.2 * k) for k in range(3)]
    states = _states("full")[1:4]
    out = rollout_batch(stack(params), ENV, stack(states), Hold(), stack(inputs), DURATION, t0=T0, chunk=2,
                        batched_params=True, batched_inputs=True)
    for k in range(3):
        _close(at(out, k), rollout(params[k], ENV, states[k], Hold(), inputs[k], DURATION, t0=T0), 1e-10, 1e-12)
    # the mass and the inputs mattered (a batch that shared them would not pass the loop above)
    other_mass = rollout(params[0], ENV, states[2], Hold(), inputs[2], DURATION, t0=T0)
    other_inputs = rollout(params[2], ENV, states[2], Hold(), inputs[0], DURATION, t0=T0)
    for other in (other_mass, other_inputs):
        assert float(jnp.abs(other.final_state.position_e - out.final_state.position_e[2]).max()) > 1e-4


def test_same_inputs_give_bit_identical_outputs():
    s = _states("full")[1]
    for a, b in ((rollout(FULL, ENV, s, Hold(), U, DURATION, t0=T0), rollout(FULL, ENV, s, Hold(), U, DURATION, t0=T0)),
                 (_batch("full", chunk=2, record=False), _batch("full", chunk=2, record=False))):
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
            assert np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)


@pytest.mark.parametrize("model, dtype", [("passive", jnp.float64), ("full", jnp.float64), ("full", jnp.float32)])
def test_a_vehicle_s_result_does_not_depend_on_its_batch_neighbours(model, dtype):
    """Bit for bit: each vehicle of the batch ends where it ends with the others in another order,
    or with other vehicles beside it (healthy ones, in place of a non-finite one and one that leaves the world), in
    a batch of the same shape (the compiled programs of the tests above). Batches of another
    width or chunk are other programs: those agree to round-off (the loop of single rollouts above)."""
    cast = (lambda x: x) if dtype == jnp.float64 else (lambda x: to_dtype(x, dtype))  # (float64: the very arrays above)
    run = lambda states: rollout_batch(cast(MODELS[model]), cast(ENV), cast(stack(states)), Hold(), cast(U), DURATION,
                                       t0=T0, method="soa", chunk=2, record=False)
    states = _states(model)
    base = run(states)
    order = [3, 5, 0, 4, 1, 2]
    shuffled = run([states[i] for i in order])
    moved = lambda s, d: replace(s, position_e=s.position_e + jnp.array([0.3, -0.2, d]))
    # 0 and 3 among new neighbours, all healthy (in place of the non-finite one and the one that leaves)
    mixed = run([states[0], moved(states[1], 0.05), moved(states[2], 0.05), states[3], moved(states[1], 0.1),
                 moved(states[2], 0.1)])
    ends = lambda tr, i: [np.asarray(a)[i] for a in jax.tree.leaves((tr.final_state, tr.final_ctrl_state, tr.status,
                                                                         tr.fail_time))]
    for i in range(len(states)):  # a rerun (float32 too)
        for a, b in zip(ends(base, i), ends(run(states), i), strict=True):
            assert np.array_equal(a, b, equal_nan=True)
    for j, i in enumerate(order):
        for a, b in zip(ends(base, i), ends(shuffled, j), strict=True):
            assert np.array_equal(a, b, equal_nan=True)
    for i in (0, 3):
        for a, b in zip(ends(base, i), ends(mixed, i), strict=True):
            assert np.array_equal(a, b, equal_nan=True)
    assert not np.array_equal(ends(base, 1)[0], ends(mixed, 1)[0])  # (the neighbours did change)


def test_one_compilation_serves_every_duration_and_segments_join_to_the_one_loop():
    """Outside jit a rollout runs its compiled loop in segments (``engine.SEGMENT_STEPS`` control
    steps each): another duration compiles nothing new, and a run of two segments (failing in
    the first: the second must keep its status and its frozen rows) equals the one loop of its
    whole length that the same rollout runs inside jit."""
    from zspuffin.sim import engine

    p, s, env = PASSIVE, _states("passive")[2], ENV
    u = replace(U, throttle=jnp.array([0.6, 0.6]))
    rollout(p, env, s, Hold(), u, 0.05)
    before = engine.advance_jit._cache_size()
    n = engine.SEGMENT_STEPS + 57  # two segments, the second partly used
    long = rollout(p, env, s, Hold(), u, n * 0.01, t0=T0)
    assert engine.advance_jit._cache_size() == before  # (the other duration and t0: no new compilation)
    inside = jax.jit(lambda p, e, s, u, t0: rollout(p, e, s, Hold(), u, n * 0.01, t0=t0))(p, env, s, u, T0)
    _close(long, inside, 1e-12, 1e-13)
    assert long.time.shape == (n + 1,) and long.state.position_e.shape == (n + 1, 3)
    # it left the world (below its floor, 1 m deep) in the first segment: rows frozen after, through the second
    assert int(long.status) == STATUS_OUT_OF_BOUNDS and float(long.fail_time) < T0 + engine.SEGMENT_STEPS * 0.01
    k = int(round((float(long.fail_time) - T0) / 0.01))
    assert np.ptp(np.asarray(long.state.position_e[k:]), axis=0).max() == 0.0
    assert np.ptp(np.asarray(long.state.position_e[:k]), axis=0).max() > 1.0


def test_an_unhealthy_initial_state_fails_at_the_start():
    """Non-finite, or outside the world: the status says which, the failure time is the start,
    and the last healthy state is the initial one (there being no other)."""
    states = _states("full")
    far = replace(states[0], position_e=jnp.array([2e4, 0.0, 0.0]))
    for s, status in ((states[4], STATUS_NONFINITE), (far, STATUS_OUT_OF_BOUNDS)):
        tr = rollout(FULL, ENV, s, Hold(), U, DURATION, t0=T0)
        assert int(tr.status) == status and float(tr.fail_time) == T0
        np.testing.assert_array_equal(tr.final_state.position_e, s.position_e)
        np.testing.assert_array_equal(tr.final_state.velocity_b, s.velocity_b)
    # one that leaves the world during the run (3 m up; at 30 m/s, after about 0.09 s) fails at the
    # end of the control step in which it left, its recorded states from then on its last healthy one
    tr = _loop("full")
    z = np.asarray(tr.state.position_e[5, :, 2])
    last = int(np.argmax(np.diff(z) == 0.0))  # the row of the last healthy state
    assert 0 < last < z.shape[0] - 1 and np.all(z[last:] == z[last]) and np.all(np.diff(z[:last + 1]) > 0)
    assert 2.5 < z[last] <= 3.0
    np.testing.assert_allclose(tr.fail_time[5], tr.time[5, last] + 0.01, rtol=1e-14)
    assert 0.05 < float(tr.fail_time[5]) - T0 < 0.15
    assert bool(np.isnan(tr.fail_time[:4]).all())


def test_structural_errors_raise_at_trace_time():
    s = STATES[0]
    with pytest.raises(ValueError, match="whole multiple"):
        rollout(FULL, ENV, s, Hold(), U, DURATION, 3e-3, 1e-2)
    with pytest.raises(ValueError, match="must be > 0"):
        rollout(FULL, ENV, s, Hold(), U, 0.0)
    batch = stack(STATES[:4])
    with pytest.raises(ValueError, match="batched params must stack 4 vehicles"):
        rollout_batch(stack([FULL, FULL]), ENV, batch, Hold(), U, DURATION, batched_params=True)
    with pytest.raises(ValueError, match="method"):
        rollout_batch(FULL, ENV, batch, Hold(), U, DURATION, method="fast")
    with pytest.raises(ValueError, match="shared params"):
        rollout_batch(stack([FULL] * 4), ENV, batch, Hold(), U, DURATION, method="soa", batched_params=True)
    with pytest.raises(ValueError, match="chunk must be >= 1"):
        rollout_batch(FULL, ENV, batch, Hold(), U, DURATION, chunk=0)


# --------------------------------------------------------------------------- the recorded trajectory
@dataclasses.dataclass(frozen=True)
class _Counting:
    """A controller whose state mixes an int32 counter with floats and a flag, and whose commands
    change every call (for the recorded trajectory's layout)."""

    def init(self, inputs, state):
        return {"n": jnp.int32(0), "height": jnp.zeros((2,)), "flag": jnp.bool_(False)}

    def __call__(self, inputs, cs, t, state):
        n = cs["n"]
        x = n.astype(inputs.throttle.dtype)
        u = replace(inputs, throttle=inputs.throttle + 0.05 * (x % 3), wing_angle_rad=inputs.wing_angle_rad + 0.01 * x)
        new = {"n": n + 1, "height": jnp.stack([state.position_e[2], t]), "flag": n % 2 == 1}
        return new, u


def test_recorded_trajectory_is_the_stepped_states_controls_and_controller_states():
    """``rollout`` records each control step as one packed vector (``sim.engine._pack``):
    unpacked, the rows are the states, controls and controller states of calling the controller
    and stepping the model (``sim.step``) by hand."""
    p = PASSIVE
    ctrl, u0, t0, sim_dt, ctrl_dt, n = _Counting(), zero_controls(), 0.25, 1e-3, 5e-3, 4
    s = _states("passive")[1]
    tr = rollout(p, ENV, s, ctrl, u0, n * ctrl_dt, sim_dt, ctrl_dt, t0)
    one_step = jax.jit(step)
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
            s = one_step(p, ENV, s, u, t0 + k * ctrl_dt + i * sim_dt, sim_dt)
    assert tr.controls.throttle.shape == (n + 1, 2) and tr.ctrl_states["n"].dtype == jnp.int32
    assert np.asarray(tr.ctrl_states["flag"]).tolist() == [False, False, True, False, True]
    assert float(jnp.abs(tr.state.velocity_b[-1] - tr.state.velocity_b[0]).max()) > 1e-3  # the states moved


# --------------------------------------------------------------------------- controller states
CPG = load_cpg_config()
CTRL, DT = CPGController(CPG.period_s), CPG.period_s
CPG_INPUTS = stack([cpg_inputs(CPG, g, length=2)
                    for g in ([(0.0, "forward")], [(0.0, "forward"), (T0 + 0.05, "yaw-w1")], [(0.0, "roll")])])
HALF = 0.1  # of DURATION


def _cpg(method, states, duration, t0, cs, devices=None):
    """Three vehicles with a CPG each (their own gaits) in chunks: "soa" 2 (padded to 4), "map" 1."""
    return rollout_batch(PASSIVE, ENV, states, CTRL, CPG_INPUTS, duration, ctrl_dt=DT, t0=t0, batched_inputs=True,
                         method=method, chunk=2 if method == "soa" else 1, ctrl_state0=cs, record=False,
                         devices=devices)


def _init(states):
    return jax.vmap(CTRL.init)(CPG_INPUTS, states)


@functools.cache
def _cpg_runs():
    states = stack(_states("passive")[:3])
    whole = _cpg("soa", states, DURATION, T0, None)  # controller.init's states, by default
    halves = {}
    for method in ("soa", "map"):
        first = _cpg(method, states, HALF, T0, _init(states))  # the same, given
        halves[method] = first, _cpg(method, first.final_state, HALF, T0 + HALF, first.final_ctrl_state)
    return states, whole, halves


def test_rollout_batch_goes_on_from_given_controller_states():
    """Two runs, the second from the first's final states and controller states, end where one
    run of both durations ends; restarting the controllers instead (their init) does not."""
    states, whole, halves = _cpg_runs()
    assert list(np.asarray(whole.status)) == [STATUS_OK] * 3
    for method, (first, second) in halves.items():
        _close((second.final_state, second.final_ctrl_state, second.status),
               (whole.final_state, whole.final_ctrl_state, whole.status), 1e-9, 1e-9)
        restarted = _cpg(method, first.final_state, HALF, T0 + HALF, _init(first.final_state))
        assert np.abs(np.asarray(restarted.final_state.wing_angle - whole.final_state.wing_angle)).max() > 1e-3
    # one vehicle, from the batch's controller state, ends where the batch does
    first, second = halves["soa"]
    one = rollout(PASSIVE, ENV, at(first.final_state, 1), CTRL, at(CPG_INPUTS, 1), HALF, ctrl_dt=DT, t0=T0 + HALF,
                  ctrl_state0=at(first.final_ctrl_state, 1))
    _close((one.final_state, one.final_ctrl_state), at((second.final_state, second.final_ctrl_state), 1), 1e-10, 1e-12)
    with pytest.raises(ValueError, match="ctrl_state0"):  # two controller states for three vehicles
        _cpg("soa", states, HALF, T0, jax.tree.map(lambda a: a[:2], first.final_ctrl_state))


@pytest.mark.parametrize("method", ["soa", "map"])
def test_given_controller_states_must_match_the_controllers_own(method):
    """A ctrl_state0 of another structure, shape or dtype than controller.init's is a ValueError
    naming the leaf (not a scan-carry error from inside JAX), for one vehicle and for batches."""
    _, _, halves = _cpg_runs()
    first = halves[method][0]
    cs = at(first.final_ctrl_state, 1)
    wrong = {"structure": (cs.phase_rad, cs.amplitude_rad),
             "shape": dataclasses.replace(cs, amplitude_rad=cs.amplitude_rad[:2]),
             "dtype": dataclasses.replace(cs, offset_rad=cs.offset_rad.astype(jnp.float32))}
    for what, bad in wrong.items():
        with pytest.raises(ValueError, match=r"ctrl_state0.*CPGController\.init" if what == "structure"
                           else r"ctrl_state0.*(amplitude_rad|offset_rad).*CPGController\.init gives shape"):
            rollout(PASSIVE, ENV, at(first.final_state, 1), CTRL, at(CPG_INPUTS, 1), HALF, ctrl_dt=DT, t0=T0 + HALF,
                    ctrl_state0=bad)
    three = lambda c: jax.tree.map(lambda a: jnp.stack([a] * 3), c)
    for what, bad in wrong.items():
        with pytest.raises(ValueError, match="ctrl_state0"):
            _cpg(method, first.final_state, HALF, T0 + HALF, three(bad))
    assert np.all(np.asarray(_cpg(method, first.final_state, HALF, T0 + HALF, three(cs)).status) == STATUS_OK)


@dataclasses.dataclass(frozen=True)
class _Counter:
    """A controller whose init gives a weakly typed number; its steps mix in the state, so the
    scan carry takes the run's dtype (float32 in a float32 run)."""

    def init(self, inputs, state):
        return {"n": jnp.asarray(0.0)}

    def __call__(self, inputs, cs, t, state):
        return {"n": cs["n"] + 1.0 + 0.0 * state.position_e[0]}, inputs


def test_a_weakly_typed_controller_state_goes_on_in_float32():
    p, env = to_dtype(PASSIVE, jnp.float32), to_dtype(ENV, jnp.float32)
    s, u = to_dtype(STATES[1], jnp.float32), to_dtype(zero_controls(), jnp.float32)
    first = rollout(p, env, s, _Counter(), u, 0.03)
    assert first.final_ctrl_state["n"].dtype == jnp.float32 and float(first.final_ctrl_state["n"]) == 3.0
    again = rollout(p, env, first.final_state, _Counter(), u, 0.03, ctrl_state0=first.final_ctrl_state)
    assert again.final_ctrl_state["n"].dtype == jnp.float32 and float(again.final_ctrl_state["n"]) == 6.0


# --------------------------------------------------------------------------- two CPU devices
def test_batches_split_over_two_cpu_devices_give_the_one_device_answer():
    # tests/conftest.py gives JAX two CPU devices (before its backend starts)
    assert len(jax.devices("cpu")) == 2
    p = MODELS["passive"]
    states = jax.vmap(lambda z: make_state(jnp.stack([0.0, 0.0, z])))(jnp.linspace(-0.4, 0.6, 8))
    ps = jax.vmap(lambda m: dataclasses.replace(p, mass=m))(jnp.linspace(1.4, 1.8, 8).astype(p.mass.dtype))
    u = zero_controls()
    us = jax.vmap(lambda a: dataclasses.replace(u, wing_angle_rad=u.wing_angle_rad + a))(jnp.linspace(0, 0.3, 8))
    cpg_states = stack(_states("passive")[:3])
    cpg_cs = _init(cpg_states)  # each vehicle's oscillators at their own phase
    cpg_cs = dataclasses.replace(cpg_cs, phase_rad=cpg_cs.phase_rad + jnp.linspace(0.0, 1.0, 3)[:, None])
    cases = [  # method "map" with per-vehicle params and inputs; "soa" in chunks, from given controller states
        lambda d: rollout_batch(ps, ENV, states, Hold(), us, DURATION, devices=d, chunk=2, batched_params=True,
                                batched_inputs=True),
        lambda d: _cpg("soa", cpg_states, DURATION, T0, cpg_cs, devices=d),
    ]
    for f in cases:
        one, two = f(1), f(2)
        # the final states stay where the devices computed them (the recorded rows are joined on the host)
        assert len(one.final_state.position_e.sharding.device_set) == 1
        assert len(two.final_state.position_e.sharding.device_set) == 2
        assert np.ptp(np.asarray(one.final_state.position_e[:, 2])) > 0.05  # different runs
        for x, y in zip(jax.tree.leaves(one), jax.tree.leaves(two), strict=True):
            np.testing.assert_allclose(y, x, rtol=1e-12, atol=1e-13)


# --------------------------------------------------------------------------- XLA settings
def test_xla_tuning_setting_is_checked_and_full_single_adds_the_llvm_option():
    """Importing zspuffin sets nothing; ``configure()`` refuses an unknown ZSPUFFIN_XLA_TUNING and
    adds the flags each value names to XLA_FLAGS (fresh processes: XLA reads them once)."""
    from zspuffin.config import LLVM_FULL_SINGLE_JAX_0_10, cpu_has_avx512

    show = ("import os, jax, zspuffin; {} print(os.environ.get('XLA_FLAGS', '')); print(jax.config.jax_enable_x64)")
    configured = show.format("zspuffin.configure(cache_dir='');")
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_ENABLE_X64")}
    def go(code, tuning, check=False):
        return subprocess.run([sys.executable, "-c", code], env=dict(env, ZSPUFFIN_XLA_TUNING=tuning),
                              capture_output=True, text=True, check=check)

    bad = go(configured, "fast")
    assert bad.returncode != 0 and "ZSPUFFIN_XLA_TUNING must be one of 0, 1, full-single (got 'fast')" in bad.stderr
    assert go(show.format(""), "1", check=True).stdout.split("\n")[:2] == ["", "False"]  # the import alone
    flags = {v: go(configured, v, check=True).stdout.split("\n")[0] for v in ("0", "1", "full-single")}
    assert flags["0"].strip() == ""
    assert "xla_cpu_small_while_loop_byte_threshold" in flags["1"] and LLVM_FULL_SINGLE_JAX_0_10 not in flags["1"]
    assert "xla_cpu_small_while_loop_byte_threshold" in flags["full-single"]
    expected = jax.__version__.startswith("0.10.") and cpu_has_avx512()
    assert (LLVM_FULL_SINGLE_JAX_0_10 in flags["full-single"]) == expected
