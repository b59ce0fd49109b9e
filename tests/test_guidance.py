"""Guidance formulas against values worked out by hand on known geometry ([F21] Ch. 12)."""
import math

import casadi as ca
import numpy as np
import pytest

from gnc_sym import guidance as g
from gnc_sym.errors import GncError, ParameterError


def test_path_errors_north_leg():
    s, y, chi = g.path_errors(30.0, 4.0, (0, 0), (100, 0))
    assert (s, y, chi) == pytest.approx((30.0, 4.0, 0.0))  # starboard of a northward path: y > 0


def test_path_errors_reversed_legs_west_and_south():
    # path going West: chi_p = -pi/2 (or pi/2 mirrored); point 10 m north of the line
    s, y, chi = g.path_errors(10.0, -30.0, (0, 0), (0, -100))
    assert chi == pytest.approx(-math.pi / 2)
    assert s == pytest.approx(30.0)
    assert y == pytest.approx(10.0)  # north of a westbound path is its starboard side
    # path going South: chi_p = pi; point 5 m east
    s, y, chi = g.path_errors(-40.0, 5.0, (0, 0), (-100, 0))
    assert abs(chi) == pytest.approx(math.pi)
    assert s == pytest.approx(40.0)
    assert y == pytest.approx(-5.0)  # east of a southbound path is its port side


def test_path_errors_diagonal():
    # 45 deg path, point (0, 10): s = 10/sqrt2, y = 10/sqrt2
    s, y, chi = g.path_errors(0.0, 10.0, (0, 0), (1, 1))
    assert chi == pytest.approx(math.pi / 4)
    assert s == pytest.approx(10 / math.sqrt(2)) and y == pytest.approx(10 / math.sqrt(2))


def test_path_errors_symbolic_matches_numeric():
    N, E = ca.SX.sym("N"), ca.SX.sym("E")
    s, y, chi = g.path_errors(N, E, (0, 0), (-100, -100))
    f = ca.Function("f", [N, E], [s, y, chi])
    got = [float(v) for v in f(-20.0, 3.0)]
    assert got == pytest.approx(list(g.path_errors(-20.0, 3.0, (0, 0), (-100, -100))))
    assert got[2] == pytest.approx(-3 * math.pi / 4)


def test_los_laws():
    assert g.los_proportional(10.0, 0.01) == pytest.approx(math.atan(-0.1))
    # on the path: course = path angle; 100 m to starboard with Δ = 100: χ_p - 45°
    assert g.los_lookahead(0.0, 0.3, 100.0) == pytest.approx(0.3)
    assert g.los_lookahead(100.0, 0.0, 100.0) == pytest.approx(-math.pi / 4)
    # southbound path, to port (y_e < 0): χ_d = π + 45° wraps to -3π/4
    assert g.los_lookahead(-100.0, math.pi, 100.0) == pytest.approx(-3 * math.pi / 4)
    with pytest.raises(ParameterError, match="'Delta'"):
        g.los_lookahead(1.0, 0.0, 0.0)
    y = ca.SX.sym("y")
    f = ca.Function("f", [y], [g.los_lookahead(y, math.pi, 100.0)])
    assert float(f(-100.0)) == pytest.approx(-3 * math.pi / 4)


def test_crab_angle_compensation():
    assert g.crab_angle(5.0, 5.0) == pytest.approx(math.pi / 4)
    # heading North through a 1 m/s current from the West (setting East) at U_r = 2:
    # ground track North needs ψ = -30°, i.e. β_c = +30°
    beta = g.crab_angle_current(0.0, 2.0, 0.0, 1.0)
    assert beta == pytest.approx(math.radians(30))
    psi_d = g.course_to_heading(0.0, beta)
    assert psi_d == pytest.approx(math.radians(-30))
    # check: ground velocity along North
    vg = 2.0 * np.array([math.cos(psi_d), math.sin(psi_d)]) + [0.0, 1.0]
    assert vg[1] == pytest.approx(0.0, abs=1e-12) and vg[0] > 0
    assert g.course_to_heading(math.pi - 0.1, -0.2) == pytest.approx(-math.pi + 0.1)
    with pytest.raises(GncError):
        g.crab_angle_current(0.0, 1.0, 0.0, 2.0)


SQUARE = [(0, 0), (2000, 0), (2000, 2000), (0, 2000)]


def test_manager_refuses_long_radius():
    with pytest.raises(ParameterError, match="parameter .R.: must be shorter than every leg"):
        g.WaypointManager([(0, 0), (100, 0), (100, 50)], 60.0)
    with pytest.raises(ParameterError, match="'R'"):
        g.WaypointManager(SQUARE, 2000.0, cyclic=True, name="R")
    # closing leg counts only when cyclic
    g.WaypointManager([(0, 0), (1000, 0), (1000, 10)], 5.0)
    with pytest.raises(ParameterError, match="parameter .R.: must be shorter than every leg"):
        g.WaypointManager([(0, 0), (1000, 0), (0, 1e-3)], 5.0, cyclic=True)
    with pytest.raises(ParameterError, match="parameter .R.: must be > 0"):
        g.WaypointManager(SQUARE, -1.0)


def test_manager_cyclic_switching_numeric_and_symbolic():
    m = g.WaypointManager(SQUARE, 100.0, cyclic=True)
    f = m.update_function()
    cases = [  # (k, N, E, expected k_next)
        (1, 1000.0, 0.0, 1), (1, 1950.0, 50.0, 2), (2, 2000.0, 1901.0, 3),
        (3, 0.0, 1950.0, 0), (0, 99.0, 0.0, 1), (0, 0.0, 150.0, 0),
    ]
    for k, N, E, want in cases:
        assert m.update(k, N, E) == want
        assert float(f(k, N, E)) == want
    a, b = m.segment(0)  # closing leg, going West
    assert list(a) == [0, 2000] and list(b) == [0, 0]
    s, y, chi, L = m.errors(0, -10.0, 1000.0)  # 10 m south of a westbound leg: port side
    assert chi == pytest.approx(-math.pi / 2) and L == pytest.approx(2000)
    assert s == pytest.approx(1000.0) and y == pytest.approx(-10.0)


def test_manager_along_track_fallback():
    m = g.WaypointManager(SQUARE, 100.0, switching="circle")
    # 300 m to the side of waypoint 1, past it along track: the circle misses
    assert m.update(1, 1950.0, 300.0) == 1
    m2 = g.WaypointManager(SQUARE, 100.0, switching="both")
    assert m2.update(1, 1950.0, 300.0) == 2
    assert m2.update(1, 1850.0, 300.0) == 1
    assert float(m2.update_function()(1, 1950.0, 300.0)) == 2


def test_manager_noncyclic_finishes():
    m = g.WaypointManager(SQUARE, 100.0)
    f = m.update_function()
    assert m.update(3, 10.0, 2000.0) == 4 and m.finished(4)
    assert float(f(3, 10.0, 2000.0)) == 4
    assert float(f(4, 10.0, 2000.0)) == 4  # stays finished
    a, b = m.segment(4)
    assert list(a) == [2000, 2000] and list(b) == [0, 2000]  # the last leg, going South
    s, y, chi, _ = m.errors(4, -50.0, 2010.0)  # 10 m east of a southbound leg: port side
    assert abs(chi) == pytest.approx(math.pi)
    assert y == pytest.approx(-10.0) and s == pytest.approx(2050.0)


def test_path_errors_broadcast_over_a_trajectory():
    import numpy as np

    from gnc_sym.guidance import path_errors

    N, E = np.array([0.0, 50.0, 100.0]), np.array([10.0, -20.0, 0.0])
    # leg heading East from (0, 0) to (0, 100): chi_p = pi/2, s = E, y_e = -N
    s, y_e, chi = path_errors(N, E, (0.0, 0.0), (0.0, 100.0))
    np.testing.assert_allclose(s, E, atol=1e-12)
    np.testing.assert_allclose(y_e, -N, atol=1e-12)
    assert float(chi) == pytest.approx(np.pi / 2)


def test_segment_frame_is_path_errors_frame_for_every_active_index():
    """The LOS model's tabled frame (N_k, E_k, chi_p, cos, sin) gives the y_e and chi_p of
    path_errors at random positions, for every active index, numerically and in CasADi."""
    import casadi as ca
    import numpy as np
    wps = [(0.0, 0.0), (1500.0, 300.0), (900.0, 2200.0), (-400.0, 800.0)]
    rng = np.random.default_rng(2)
    for cyclic in (True, False):
        m = g.WaypointManager(wps, 50.0, cyclic=cyclic)
        ks = ca.SX.sym("k")
        frame = ca.Function("frame", [ks], [ca.vertcat(*m.segment_frame(ks))])
        for k in range(len(wps)):   # k = 0 of an open path heads for waypoint 1 as k = 1
            Nk, Ek, chi, c, s = m.segment_frame(k)
            np.testing.assert_allclose(np.array(frame(k)).ravel(), [Nk, Ek, chi, c, s],
                                       rtol=0, atol=1e-12)
            for N, E in rng.uniform(-3000, 3000, size=(5, 2)):
                _s, y_ref, chi_ref = g.path_errors(N, E, *m.segment(k))
                assert chi == pytest.approx(chi_ref, abs=1e-15)
                assert -(N - Nk) * s + (E - Ek) * c == pytest.approx(y_ref, abs=1e-9)
