"""The shipped experiments' trajectories, as tests/test_regression.py and tools/record_regression.py
run them: the default scenarios of ``zspuffin reproduce``, each for REGRESSION_DURATION_S seconds."""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

REGRESSION_DURATION_S = 1.5
OUT_FILE = Path(__file__).resolve().parent / "data" / "regression.npz"


def run_cases() -> dict[str, np.ndarray]:
    from zspuffin.app import reproduce as rp
    from zspuffin.app.runner import run_scenario
    from zspuffin.scenarios import shared_template

    arrays = {}
    for name in rp.default_scenarios():
        res = run_scenario(name, duration=REGRESSION_DURATION_S, shared=shared_template)
        arrays[f"{name}/time"] = np.asarray(res.time)
        for key, leaf in jax.tree_util.tree_leaves_with_path(res.states):
            arrays[f"{name}/state{jax.tree_util.keystr(key)}"] = np.asarray(leaf)
        for key, leaf in jax.tree_util.tree_leaves_with_path(res.controls):
            arrays[f"{name}/controls{jax.tree_util.keystr(key)}"] = np.asarray(leaf)
        arrays[f"{name}/status"] = np.asarray(res.status)
    return arrays
