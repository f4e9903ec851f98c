"""Stability margins of a broken loop (analysis/margins.py) against the closed form of a textbook
loop (the shipped vehicle's level-flight pitch loop: tests/test_flight.py, beside the trim it needs)."""

import math

import numpy as np
import pytest
from scipy.signal import cont2discrete

from zspuffin.analysis.margins import loop_margins, margins_of
from zspuffin.control.flight import LevelController
from zspuffin.environment import make_environment
from zspuffin.vehicle.loader import load_vehicle


@pytest.mark.parametrize("K", [2.0, 4.0, 6.0])
def test_margins_of_a_third_order_loop_are_its_closed_form(K):
    """Plant K/(s+1)^3 under unit negative feedback, sampled with a zero-order hold at 1 ms: phase
    crossover at w = sqrt(3), where |L| = K/8 (gain margin 8/K); gain crossover at
    w_c = sqrt(K^(2/3) - 1), phase margin 180 - 3 atan(w_c) deg. The hold's half-step delay moves
    them by about w dt / 2 (0.05 deg)."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -3.0, -3.0]])
    dt = 1e-3
    Ad, Bd, Cd, _, _ = cont2discrete((A, np.array([[0.0], [0.0], [1.0]]), np.array([[K, 0.0, 0.0]]), np.zeros((1, 1))),
                                     dt, method="zoh")
    m = margins_of(Ad, Bd, -Cd, np.zeros((1, 1)), dt)  # the command is minus the output
    wc = math.sqrt(K ** (2 / 3) - 1)
    assert m.gain_margin_up == pytest.approx(8 / K, rel=3e-3)
    assert m.gain_margin_down == 0.0  # (no lower limit: zero gain leaves the stable plant)
    assert m.phase_margin_deg == pytest.approx(180 - 3 * math.degrees(math.atan(wc)), abs=0.1)
    assert m.gain_crossover_hz == pytest.approx(wc / (2 * math.pi), rel=1e-3)
    assert (m.spectral_radius < 1.0) == (K < 8.0)


def test_a_channel_must_be_an_actuator():
    p = load_vehicle()
    with pytest.raises(ValueError, match="must be 'throttle' or 'wing_angle_rad'"):
        loop_margins(p, make_environment(), LevelController(), None, None, None, ("rudder", 0))
