"""Mutation-score tests of gnc_sym/guidance.py (issue 24).

Independent sources: geometry worked by hand in the comments (legs, circles of acceptance on
their boundary, turn radii V_g²/(g tan φ)), and the numeric branch of each law against its
CasADi branch evaluated by CasADi at the same point.
"""
import math

import casadi as ca
import numpy as np
import pytest

from gnc_sym import guidance as g
from gnc_sym.errors import ParameterError

SQUARE = [(0.0, 0.0), (2000.0, 0.0), (2000.0, 2000.0), (0.0, 2000.0)]


def test_waypoint_manager_refusals_name_the_rule():
    with pytest.raises(ParameterError, match="'waypoints': must be a list of at least two"):
        g.WaypointManager([(0.0, 0.0)], 1.0)
    with pytest.raises(ParameterError, match="'waypoints': must be a list of at least two"):
        g.WaypointManager([(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)], 0.1)
    with pytest.raises(ParameterError, match="'waypoints': must be finite"):
        g.WaypointManager([(0.0, 0.0), (float("nan"), 1.0)], 0.1)
    with pytest.raises(ParameterError, match="'switching': must be 'circle'"):
        g.WaypointManager(SQUARE, 10.0, switching="sphere")
    with pytest.raises(ParameterError, match="waypoints 1 and 2 coincide"):
        g.WaypointManager([(0.0, 0.0), (5.0, 0.0), (5.0, 0.0)], 1.0)
    with pytest.raises(ParameterError, match="waypoints 2 and 0 coincide"):
        g.WaypointManager([(0.0, 0.0), (5.0, 0.0), (0.0, 0.0)], 1.0, cyclic=True)
    # R equal to the shortest leg (3 m, waypoint 1 to 2) is refused, just below is accepted
    with pytest.raises(ParameterError, match="waypoint 1 to 2, is 3 m"):
        g.WaypointManager([(0.0, 0.0), (10.0, 0.0), (10.0, 3.0)], 3.0, name="R_acc")
    m = g.WaypointManager([(0.0, 0.0), (10.0, 0.0), (10.0, 3.0)], 2.999)
    assert m.R == 2.999 and m.n == 3 and list(m.legs) == [10.0, 3.0]
    assert "n=3" in repr(m) and "cyclic=False" in repr(m)


@pytest.mark.parametrize("cyclic, k, prev, act", [
    (False, 0, 0, 1), (False, 1, 0, 1), (False, 3, 2, 3), (False, 4, 2, 3), (False, 7, 2, 3),
    (True, 0, 3, 0), (True, 1, 0, 1), (True, 3, 2, 3)])
def test_segment_lookup_numeric_and_symbolic(cyclic, k, prev, act):
    m = g.WaypointManager(SQUARE, 100.0, cyclic=cyclic)
    a, b = m.segment(k)
    assert list(a) == list(SQUARE[prev]) and list(b) == list(SQUARE[act])
    ks = ca.SX.sym("k")
    sa, sb = m.segment(ks)
    f = ca.Function("f", [ks], [sa, sb])
    fa, fb = f(k)
    assert np.ravel(fa).tolist() == list(SQUARE[prev]) and np.ravel(fb).tolist() == list(SQUARE[act])
    # the path frame of the same segment: origin at the previous waypoint, chi_p along the leg
    chi = math.atan2(SQUARE[act][1] - SQUARE[prev][1], SQUARE[act][0] - SQUARE[prev][0])
    want = (SQUARE[prev][0], SQUARE[prev][1], chi, math.cos(chi), math.sin(chi))
    assert m.segment_frame(k) == pytest.approx(want, abs=1e-12)
    fr = ca.Function("fr", [ks], list(m.segment_frame(ks)))
    assert [float(v) for v in fr(k)] == pytest.approx(want, abs=1e-12)


@pytest.mark.parametrize("switching, N, E, want", [
    ("circle", 1900.0, 0.0, 1.0),            # exactly on the circle of radius 100: reached
    ("circle", 1899.0, 0.0, 0.0),
    ("circle", 2000.0, 100.0, 1.0),
    ("along_track", 1900.0, 500.0, 1.0),     # s = 1900 = L - R exactly: reached
    ("along_track", 1899.0, 0.0, 0.0),
    ("both", 1899.0, 0.0, 0.0),
    ("both", 1950.0, 500.0, 1.0),
    ("both", 1960.0, 0.0, 1.0),
])
def test_reached_boundaries_numeric_and_symbolic(switching, N, E, want):
    m = g.WaypointManager(SQUARE, 100.0, switching=switching)
    assert m.reached(1, N, E) == want
    k, n, e = ca.SX.sym("k"), ca.SX.sym("N"), ca.SX.sym("E")
    f = ca.Function("f", [k, n, e], [m.reached(k, n, e)])
    assert float(f(1, N, E)) == want
    # a radius given at the call replaces the manager's (a compiled loop's parameter)
    assert m.reached(1, 1850.0, 0.0, R=150.0) == 1.0
    assert float(ca.Function("h", [k, n, e], [m.reached(k, n, e, R=150.0)])(1, 1850.0, 0.0)) == 1.0


def test_finished_path_does_not_switch_again_and_cyclic_wraps():
    m = g.WaypointManager(SQUARE, 100.0)
    # k = 4 = n: finished, at the last waypoint (0, 2000) the test is not reported again
    assert m.reached(4, 0.0, 2000.0) == 0.0 and m.update(4, 0.0, 2000.0) == 4.0
    assert m.reached(3, 0.0, 2000.0) == 1.0 and m.update(3, 0.0, 2000.0) == 4.0
    assert m.finished(4) and not m.finished(3)
    mc = g.WaypointManager(SQUARE, 100.0, cyclic=True)
    assert mc.update(3, 0.0, 2000.0) == 0.0 and not mc.finished(4)
    assert mc.update(0, 0.0, 0.0) == 1.0 and mc.update(0, 500.0, 0.0) == 0.0
    f = mc.update_function()
    assert float(f(3, 0.0, 2000.0)) == 0.0 and float(f(2, 2000.0, 2000.0)) == 3.0


def test_los_model_outputs_by_hand():
    from gnc_sym.simulate import simulate

    m = g.WaypointManager(SQUARE, 100.0).los_model(Delta=200.0)
    assert m.input_names == ["N", "E"] and m.state_names == ["waypoint"]
    # on leg 0 -> 1 (north), 50 m east of it: y_e = 50, psi_d = atan(-50/200)
    r = simulate(m.step(0.1), {"waypoint": 1.0}, 2, inputs={"N": [500.0, 500.0], "E": [50.0, 50.0]})
    assert r["y_e"][0] == pytest.approx(50.0) and r["chi_p"][0] == pytest.approx(0.0)
    assert r["psi_d"][0] == pytest.approx(math.atan(-0.25))


def test_los_laws_and_crab_by_hand():
    assert g.los_proportional(10.0, 0.02) == pytest.approx(math.atan(-0.2))
    y, k = ca.SX.sym("y"), ca.SX.sym("k")
    fp = ca.Function("fp", [y, k], [g.los_proportional(y, k)])
    assert float(fp(10.0, 0.02)) == pytest.approx(math.atan(-0.2))
    assert float(fp(-40.0, 0.05)) == pytest.approx(math.atan(2.0))
    assert g.los_lookahead(-30.0, 0.5, 60.0) == pytest.approx(0.5 + math.atan(0.5))
    # across the cut: chi_p = 3.1, chi_r = atan(1) -> wrapped to 3.1 + pi/4 - 2 pi
    assert g.los_lookahead(-1.0, 3.1, 1.0) == pytest.approx(3.1 + math.pi / 4 - 2 * math.pi)
    with pytest.raises(ParameterError, match="'Delta'"):
        g.los_lookahead(1.0, 0.0, 0.0)
    assert g.crab_angle(3.0, 4.0) == pytest.approx(math.atan2(4.0, 3.0))
    u, v = ca.SX.sym("u"), ca.SX.sym("v")
    assert float(ca.Function("f", [u, v], [g.crab_angle(u, v)])(3.0, -4.0)) == pytest.approx(
        math.atan2(-4.0, 3.0))
    assert g.course_to_heading(3.0, -0.5) == pytest.approx(3.5 - 2 * math.pi)
    # course east, current 1 m/s north at 2 m/s through the water: V_perp = -1, beta = asin(-1/2)
    assert g.crab_angle_current(math.pi / 2, 2.0, 1.0, 0.0) == pytest.approx(-math.pi / 6)
    s = [ca.SX.sym(n) for n in "abcd"]
    fc = ca.Function("f", s, [g.crab_angle_current(*s)])
    assert float(fc(math.pi / 2, 2.0, 1.0, 0.0)) == pytest.approx(-math.pi / 6)
    with pytest.raises(Exception, match="cross current 2 m/s is not below"):
        g.crab_angle_current(math.pi / 2, 2.0, 2.0, 0.0)


def test_min_turn_radius_and_radius_check_by_hand():
    # 20 m/s at 45 deg bank: R = 400 / 9.81
    assert g.min_turn_radius(20.0, math.pi / 4) == pytest.approx(400 / 9.81)
    assert g.min_turn_radius(20.0, math.pi / 4, g=10.0) == pytest.approx(40.0)
    with pytest.raises(ParameterError, match="'phi_max': must be below pi/2"):
        g.min_turn_radius(20.0, math.pi / 2)
    with pytest.raises(ParameterError, match="'g'"):
        g.min_turn_radius(20.0, 0.5, g=0.0)
    # a Dubins radius just above R_min = 40 m is accepted, below refused
    p = g.dubins([0, 0], 0.0, [500, 0], 0.0, 40.000001, Vg=20.0, phi_max=math.pi / 4, g=10.0)
    assert p.length == pytest.approx(500.0)
    with pytest.raises(ParameterError, match="'R': must be >= the turn radius"):
        g.dubins([0, 0], 0.0, [500, 0], 0.0, 39.9, Vg=20.0, phi_max=math.pi / 4, g=10.0)


def test_followers_refusals():
    with pytest.raises(ParameterError, match="'q': must have a horizontal component"):
        g.straight_line_follower([0, 0, 0], 0.0, [0, 0, 0], [0, 0, 1], 1.0, 0.1)
    with pytest.raises(ParameterError, match="'k_path'"):
        g.straight_line_follower([0, 0, 0], 0.0, [0, 0, 0], [1, 0, 0], 1.0, 0.0)
    # chi_inf = pi/2 exactly is allowed
    chi_c, _h, e = g.straight_line_follower([0, 10, 0], 0.0, [0, 0, 0], [1, 0, 0], math.pi / 2, 1e9)
    assert e == pytest.approx(10.0) and chi_c == pytest.approx(-math.pi / 2, abs=1e-6)
    with pytest.raises(ParameterError, match="'rho'"):
        g.orbit_follower([0, 0, 0], 0.0, [1, 0, 0], 0.0, 1, 1.0)
    with pytest.raises(ParameterError, match="'k_orbit'"):
        g.orbit_follower([0, 0, 0], 0.0, [1, 0, 0], 1.0, 1, 0.0)
    with pytest.raises(ParameterError, match="'lam'"):
        g.orbit_follower([0, 0, 0], 0.0, [1, 0, 0], 1.0, 0, 1.0)
    # inside the orbit (d = rho / 2), clockwise at the north point: pi/2 + atan(-k/2) + 0
    chi_c, _h, d = g.orbit_follower([50.0, 0.0, 0.0], 0.0, [0, 0, 0], 100.0, 1, 2.0)
    assert d == pytest.approx(-50.0) and chi_c == pytest.approx(math.pi / 2 + math.atan(-1.0))


def test_path_manager_armed_state_by_hand():
    """The 'armed' flag of a long arc: 1 once the opposite half-plane was entered, 0 again (not
    any other value) when the segment switches ([BM12] Algorithm 8)."""
    pm = g.PathManager.fillets([[0, 0], [500, 0], [500, 600]], 100.0)
    m = pm.follower_model()
    upd = ca.Function("u", [m.x, m.u, m.p], [ca.vertcat(*[m.updates[n] for n in m.state_names])])
    pv = m.param_values()
    si, ai = m.state_names.index("segment"), m.state_names.index("armed")

    def step(seg, armed, pn, pe):
        x = [0.0, 0.0]
        x[si], x[ai] = seg, armed
        d = {"p_n": pn, "p_e": pe, "h": 100.0, "chi": 0.0}
        out = np.array(upd(x, [d[n] for n in m.input_names], pv)).ravel()
        return out[si], out[ai]

    # line 0 ends at H((400, 0), north): before it, the point is in the opposite half-plane
    assert step(0, 0.0, 300.0, 0.0) == (0.0, 1.0)
    assert step(0, 1.0, 300.0, 0.0) == (0.0, 1.0)          # stays armed
    assert step(0, 1.0, 401.0, 0.0) == (1.0, 0.0)          # switches, disarmed to exactly 0
    assert step(0, 0.0, 401.0, 0.0) == (1.0, 0.0)


def test_fillets_need_both_tangent_lengths_of_a_leg():
    # a right-angle fillet of R = 100 needs R / tan(45 deg) = 100 m on each leg at the corner:
    # the first leg is 50 m long, so the fillet does not fit
    with pytest.raises(ParameterError, match="waypoints 0 and 1 are 50 m apart.*allow \\(100 m\\)"):
        g.PathManager.fillets([[0, 0], [50, 0], [50, 500]], 100.0)
    # two right-angle corners 150 m apart need 100 + 100 = 200 m between them
    with pytest.raises(ParameterError, match="waypoints 1 and 2 are 150 m apart.*allow \\(200 m\\)"):
        g.PathManager.fillets([[0, 0], [500, 0], [500, 150], [1000, 150]], 100.0)
    # a leg shorter than the fillets by 1e-9 m: the message prints the two lengths apart
    # (two right-angle corners of R = 100 need exactly 200 m; the leg is 200 - 1e-9 m)
    with pytest.raises(ParameterError,
                       match=r"are 199\.999999999 m apart.*allow \(200 m\)"):
        g.PathManager.fillets([[0, 0], [500, 0], [500, 200 - 1e-9], [1000, 200 - 1e-9]], 100.0)
    # 201 m apart: they fit, and a straight-through waypoint adds no fillet
    pm = g.PathManager.fillets([[0, 0], [500, 0], [500, 201], [1000, 201]], 100.0)
    assert [s["kind"] for s in pm.segments] == ["line", "orbit", "line", "orbit", "line"]
    pm = g.PathManager.fillets([[0, 0], [300, 0], [600, 0]], 100.0)
    assert [s["kind"] for s in pm.segments] == ["line"]


def test_fillet_of_a_60_degree_turn_is_tangent_to_both_legs():
    # north, then 60 deg to the right at w1 = (500, 0): the legs meet at 120 deg, so the tangent
    # length is R / tan(60 deg) = R / sqrt(3) and the centre is R from both legs
    R = 90.0
    w1 = np.array([500.0, 0.0])
    qa, qb = np.array([1.0, 0.0]), np.array([0.5, math.sqrt(3) / 2])
    pm = g.PathManager.fillets([[0, 0], list(w1), list(w1 + 400 * qb)], R)
    line, orbit, last = pm.segments
    c = orbit["c"][:2]
    t = R / math.sqrt(3)
    assert line["z"][:2] == pytest.approx(w1 - t * qa) and orbit["z"][:2] == pytest.approx(w1 + t * qb)
    for z, q in ((line["z"][:2], qa), (orbit["z"][:2], qb)):
        assert np.linalg.norm(c - z) == pytest.approx(R)           # the tangent point is on it
        assert (c - z) @ q == pytest.approx(0.0, abs=1e-9)         # and the radius normal to the leg
    assert orbit["lam"] == 1.0 and orbit["rho"] == R               # a right (clockwise) turn
    assert last["r"][:2] == pytest.approx(w1 + t * qb)


def _outputs(m, x, d):
    """The guidance Model ``m``'s outputs by name at state ``x`` and inputs ``d`` (by name), at
    its default parameters."""
    y = ca.Function("y", [m.x, m.u, m.p], [m.y])
    return dict(zip(m.output_names, np.array(y(x, [d[n] for n in m.input_names],
                                                 m.param_values())).ravel()))


def test_path_manager_outputs_are_finite_at_the_table_placeholders():
    # on the first line, exactly at its start (0, 0), which is also the placeholder centre of
    # the line rows: the command is the line's course, not NaN from the orbit branch
    pm = g.PathManager.fillets([[0, 0], [500, 0], [500, 600]], 100.0)
    m = pm.follower_model()
    out = _outputs(m, [0.0, 0.0], {"p_n": 0.0, "p_e": 0.0, "h": 0.0, "chi": 0.0})
    assert out["chi_c"] == 0.0 and out["e_path"] == 0.0 and out["h_c"] == 0.0


def test_errors_leg_length_numeric_and_symbolic_by_hand():
    # a 3-4-5 leg from (0, 0) to (300, 400) (N, E), chi_p = atan2(400, 300): L = 500; the point
    # (N, E) = (300, 0) lies s = 300 cos chi_p = 180 along it and y_e = −300 sin chi_p = −240
    # (port side): by hand
    m = g.WaypointManager([(0.0, 0.0), (300.0, 400.0), (0.0, 900.0)], 10.0)
    want = (180.0, -240.0, math.atan2(400.0, 300.0), 500.0)
    assert m.errors(0, 300.0, 0.0) == pytest.approx(want, abs=1e-9)
    ks, N, E = ca.SX.sym("k"), ca.SX.sym("N"), ca.SX.sym("E")
    f = ca.Function("f", [ks, N, E], list(m.errors(ks, N, E)))
    assert [float(v) for v in f(0, 300.0, 0.0)] == pytest.approx(want, abs=1e-9)
    # state k = 2 flies the second leg, (300, 400) -> (0, 900): L = hypot(300, 500)
    assert float(f(2, 300.0, 400.0)[3]) == pytest.approx(math.hypot(300.0, 500.0), abs=1e-9)


def test_dubins_manager_waits_only_on_arcs_longer_than_a_half_turn():
    # north at (0, 0) to east at (100, 100), R = 100: one quarter turn right about (0, 100), a
    # line of length 0 and an arc of length 0 (all shorter than a half turn, pi R): no waiting
    pm = g.PathManager.dubins_path([([0.0, 0.0, -100.0], 0.0),
                                    ([100.0, 100.0, -100.0], math.pi / 2)], 100.0)
    T = pm.table()
    assert T[:, 0].tolist() == [0.0, 1.0, 0.0]
    assert T[0, 7:10].tolist() == pytest.approx([0.0, 100.0, -100.0], abs=1e-9)
    assert T[:, 18].tolist() == [0.0, 0.0, 0.0]
    # the goal behind (south at (-200, 0)): the first arc is more than a half turn, it waits
    pm2 = g.PathManager.dubins_path([([0.0, 0.0, -100.0], 0.0),
                                     ([-200.0, 0.0, -100.0], math.pi)], 100.0)
    assert pm2.table()[0, 18] == 1.0


def test_crab_angle_current_off_the_axes_numeric_and_symbolic():
    # chi_d = 30°, U_r = 2, current (V_N, V_E) = (1, 0.4): V_perp = −1·sin 30° + 0.4·cos 30°
    # = −0.5 + 0.2·√3, beta_c = asin(V_perp / 2) (sin 30° = 1/2 exactly, unlike the 90° cases)
    want = math.asin((-0.5 + 0.2 * math.sqrt(3.0)) / 2.0)
    assert g.crab_angle_current(math.pi / 6, 2.0, 1.0, 0.4) == pytest.approx(want, abs=1e-12)
    s = [ca.SX.sym(n) for n in ("chi_d", "U_r", "V_N", "V_E")]
    fc = ca.Function("f", s, [g.crab_angle_current(*s)])
    assert float(fc(math.pi / 6, 2.0, 1.0, 0.4)) == pytest.approx(want, abs=1e-12)


def test_dubins_sample_has_no_repeated_point_at_a_zero_length_arc():
    # from (0, 0) north to (500, 0) north: RSR with two arcs of length 0 and the 500 m straight;
    # every ds = 100 m: the start and 5 points on the straight, none repeated
    p = g.dubins([0, 0], 0.0, [500, 0], 0.0, 50.0)
    assert [L for _k, L, *_r in p.segments] == [0.0, 500.0, 0.0]
    assert p.sample(100.0).tolist() == [[0.0, 0.0], [100.0, 0.0], [200.0, 0.0], [300.0, 0.0],
                                        [400.0, 0.0], [500.0, 0.0]]


def _update(m):
    return ca.Function("u", [m.x, m.u, m.p], [ca.vertcat(*[m.updates[n] for n in m.state_names])])


def test_guidance_models_states_are_held_between_updates():
    # the waypoint and segment indices and the armed flag change only at the discrete update:
    # their continuous rates are 0 ([F21] §12.4, [BM12] Algorithm 8), at any state and input
    los = g.WaypointManager(SQUARE, 100.0).los_model(Delta=200.0)
    assert los.xdot([1.0], {"N": 30.0, "E": -40.0}).tolist() == [0.0]
    pm = g.PathManager.fillets([[0, 0], [500, 0], [500, 600]], 100.0)
    m = pm.follower_model()
    d = {"p_n": 300.0, "p_e": 20.0, "h": 100.0, "chi": 0.3}
    for x in ([0.0, 0.0], [1.0, 1.0], [2.0, 0.0]):
        assert m.xdot(x, d).tolist() == [0.0, 0.0]


def test_path_manager_default_orbit_gain_is_two():
    # on the fillet (segment 1, a right turn about c with rho = 100) at 150 m due north of c:
    # chi_c = phi + lam (pi/2 + atan(k_orbit (d - rho) / rho)) = 0 + (pi/2 + atan(2 * 0.5))
    pm = g.PathManager.fillets([[0, 0], [500, 0], [500, 600]], 100.0)
    m = pm.follower_model()
    orbit = pm.segments[1]
    assert orbit["kind"] == "orbit" and orbit["rho"] == 100.0 and orbit["lam"] == 1.0
    c = orbit["c"]
    out = _outputs(m, [1.0, 0.0], {"p_n": c[0] + 150.0, "p_e": c[1], "h": 0.0, "chi": 0.0})
    assert out["chi_c"] == pytest.approx(math.pi / 2 + math.atan(1.0), abs=1e-12)
    assert out["e_path"] == pytest.approx(50.0)


def test_path_manager_half_plane_of_a_climbing_leg_counts_the_altitude():
    # waypoints (N, E, D): the first leg climbs 100 m over 500 m, then a level right angle turn.
    # By [BM12] §11.1 the first line ends at H(z, q0), z = w1 - R / tan(rho/2) q0, with
    # rho = acos(-q0 . q1) = 90 deg: tan 45 deg = 1. A point 1 m past z along q0 switches to the
    # fillet, 1 m short of it does not (the altitude term (-h - z_d) q0_d is 19.6 m of the sum)
    w = np.array([[0.0, 0.0, -100.0], [500.0, 0.0, -200.0], [500.0, 600.0, -200.0]])
    R = 100.0
    q0 = (w[1] - w[0]) / np.linalg.norm(w[1] - w[0])
    z = w[1] - R * q0
    pm = g.PathManager.fillets(w, R)
    m = pm.follower_model()
    upd = _update(m)
    si, ai = m.state_names.index("segment"), m.state_names.index("armed")
    for s_, want in ((1.0, 1.0), (-1.0, 0.0)):
        p = z + s_ * q0
        d = {"p_n": p[0], "p_e": p[1], "h": -p[2], "chi": 0.0}
        x = [0.0, 0.0]
        out = np.array(upd(x, [d[n] for n in m.input_names], m.param_values())).ravel()
        assert out[si] == want, (s_, out)


def test_path_manager_armed_flag_holds_on_the_last_segment():
    # on the last segment there is nothing to switch to: a flag once set stays 1 whatever side
    # of the (placeholder) half-plane the aircraft is on ([BM12] Algorithm 8: reset on a switch)
    pm = g.PathManager.fillets([[0, 0], [500, 0], [500, 600]], 100.0)
    m = pm.follower_model()
    upd = _update(m)
    si, ai = m.state_names.index("segment"), m.state_names.index("armed")
    x = [0.0, 0.0]
    x[si], x[ai] = 2.0, 1.0
    for pn, pe in ((500.0, 700.0), (500.0, 300.0), (0.0, 0.0)):
        d = {"p_n": pn, "p_e": pe, "h": 100.0, "chi": 0.0}
        out = np.array(upd(x, [d[n] for n in m.input_names], m.param_values())).ravel()
        assert (out[si], out[ai]) == (2.0, 1.0)


def test_fillets_every_line_starts_where_the_fillet_before_it_ends():
    # five waypoints, three right-angle fillets of R = 100 (tangent length R / tan 45 deg = R):
    # line k + 1 starts on leg k + 1, R past its first waypoint along it
    pm = g.PathManager.fillets([[0, 0], [500, 0], [500, 600], [1100, 600], [1100, 1200]], 100.0)
    kinds = [s["kind"] for s in pm.segments]
    assert kinds == ["line", "orbit"] * 3 + ["line"]
    for k, r in ((2, [500.0, 100.0, 0.0]), (4, [600.0, 600.0, 0.0]), (6, [1100.0, 700.0, 0.0])):
        assert pm.segments[k]["r"] == pytest.approx(r, abs=1e-9), k


def test_path_manager_default_line_gain_by_hand():
    # on the first line (north through the origin), 50 m to its right (east): e_py = 50 m and
    # chi_c = chi_q - chi_inf (2/pi) atan(k_path e_py) = 0 - 60 deg (2/pi) atan(0.02 * 50)
    #       = -(pi/3)(2/pi)(pi/4) = -pi/6 with the defaults chi_inf = 60 deg, k_path = 0.02
    pm = g.PathManager.fillets([[0, 0], [500, 0], [500, 600]], 100.0)
    m = pm.follower_model()
    out = _outputs(m, [0.0, 0.0], {"p_n": 100.0, "p_e": 50.0, "h": 0.0, "chi": 0.0})
    assert out["chi_c"] == pytest.approx(-math.pi / 6, abs=1e-12)
    assert out["e_path"] == pytest.approx(50.0)
