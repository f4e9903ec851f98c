"""The shipped experiments' trajectories are those recorded before the one-formulation refactor
(tests/data/regression.npz, tools/record_regression.py), to round-off.

A change of the physics moves them on purpose: then re-record, and say so in the commit."""

import functools

import numpy as np

from regression_cases import OUT_FILE, run_cases

_first_run = functools.cache(run_cases)  # (both tests below read it: the cases run once more, not twice)

# round-off of a reordered sum (1e-16 relative) grows over 1.5 s of the dynamics; a physics change
# of even 1e-6 of one term moves these trajectories by far more
RTOL, ATOL = 1e-8, 1e-9


def test_shipped_experiments_unchanged_to_round_off():
    recorded = np.load(OUT_FILE)
    now = _first_run()
    assert sorted(now) == sorted(recorded.files)
    worst = {}
    for key in recorded.files:
        a, b = now[key], recorded[key]
        assert a.shape == b.shape, key
        if a.dtype.kind == "f":
            err = np.max(np.abs(a - b) / (ATOL + RTOL * np.abs(b)), initial=0.0)
            worst[key] = err
        else:
            np.testing.assert_array_equal(a, b, err_msg=key)
    bad = {k: v for k, v in worst.items() if v > 1.0}
    assert not bad, f"trajectories moved beyond round-off (error / tolerance): {bad}"


def test_every_shipped_scenario_reruns_bit_for_bit():
    """Determinism: the default scenarios of ``zspuffin reproduce`` run again in the same process
    (float64, the shared rollout) give the same trajectories, states, commands and statuses to the
    last bit. (float32: tests/test_supervisor.py; the sensed state: tests/test_sensors.py; batches:
    tests/test_batching.py.)"""
    first, again = _first_run(), run_cases()
    assert sorted(first) == sorted(again)
    for key in first:
        assert np.array_equal(first[key], again[key], equal_nan=True), key
