"""Record (or compare) the shipped experiments' trajectories for tests/test_regression.py.

    python tools/record_regression.py            # writes tests/data/regression.npz

Each default scenario of ``zspuffin reproduce`` (experiments, blueprint, physics checks) is run
for REGRESSION_DURATION_S seconds through ``runner.run_scenario`` exactly as reproduce runs it
(the supervised ones through the shared compilation), and every recorded state row is kept.
Recorded once before a refactor of the physics; the test then demands the same trajectories to
round-off. Re-record only after a deliberate physics change, and say so in the commit.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from regression_cases import OUT_FILE, run_cases  # noqa: E402

if __name__ == "__main__":
    import zspuffin

    zspuffin.configure(cpu_devices=2)  # as tests/conftest.py: float64, the test suite's devices
    arrays = run_cases()
    np.savez_compressed(OUT_FILE, **arrays)
    print(f"wrote {OUT_FILE}: {len(arrays)} arrays")
