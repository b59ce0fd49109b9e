"""Interactive loops (issue 20): the sliders' callbacks driven headless; no compile on a move."""
import math

import numpy as np
import pytest

pytest.importorskip("ipywidgets")

from gnc_sym import codegen
from gnc_sym.derivations import interactive


def _omega_n(zeta, omega_b):
    # closed form of the -3 dB bandwidth of w_n^2/(s^2 + 2 zeta w_n s + w_n^2), worked by hand
    return omega_b / math.sqrt(1 - 2 * zeta ** 2 + math.sqrt(4 * zeta ** 4 - 4 * zeta ** 2 + 2))


def test_ship_sliders_resimulate_without_compiling():
    ex = interactive.ship_loop(steps=3000)
    assert set(ex.sliders) == {"T", "K", "zeta", "omega_b", "U", "Delta"}
    assert ex.error is None and ex.runs == 1
    compiles, first = codegen.stats().compiles, ex.last
    moves = {"T": 40.0, "K": 0.2, "zeta": 0.8, "omega_b": 0.4, "U": 8.0, "Delta": 250.0}
    for name, value in moves.items():
        ex.sliders[name].value = value          # the widget's observer runs the callback
    assert ex.runs == 1 + len(moves) and ex.error is None
    assert codegen.stats().compiles == compiles
    wn = _omega_n(0.8, 0.4)
    assert ex.last["Kp"] == pytest.approx(40.0 * wn ** 2 / 0.2, rel=1e-9)
    assert ex.last["Kd"] == pytest.approx((2 * 0.8 * wn * 40.0 - 1) / 0.2, rel=1e-9)
    # U = 8 m/s: the first 10 s of the leg along North cover about U t (the ship starts on it)
    k = int(10 / 0.1)
    assert ex.last["N"][k] == pytest.approx(8.0 * 10, rel=0.02)
    assert not np.allclose(ex.last["N"], first["N"])
    # the figure was redrawn from the new run
    line = ex.axes[0].get_lines()[1]
    assert np.allclose(line.get_ydata(), ex.last["N"])


def test_ship_slider_refused_design_is_shown_not_raised():
    ex = interactive.ship_loop(steps=500)
    ex.sliders["T"].value = 5.0
    ex.sliders["zeta"].value = 0.5
    ex.sliders["omega_b"].value = 0.05     # 2 zeta omega_n T < 1: K_d < 0
    assert ex.last is None and "zeta" in ex.error


def test_uav_sliders_resimulate_without_compiling():
    ex = interactive.uav_altitude_loop(steps=1500)
    assert set(ex.sliders) == {"k1", "k2", "Va"} and ex.error is None
    compiles, first = codegen.stats().compiles, ex.last
    ex.sliders["k1"].value = 1.0
    ex.sliders["k2"].value = 3.0
    ex.sliders["Va"].value = 30.0
    assert ex.runs == 4 and ex.error is None
    assert codegen.stats().compiles == compiles
    assert not np.allclose(ex.last["h"], first["h"])
    assert ex.last["h"][0] == pytest.approx(100.0)        # the loop starts level at 100 m
