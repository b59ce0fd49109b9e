"""Dubins paths, the path followers and the fillet path manager (gnc_sym.guidance, [BM12] ch. 10-11).

Independent sources: the Dubins lengths of Shkel & Lumelsky's normalised closed forms (as in
LaValle, *Planning Algorithms* §15.3.1 and A. Walker's dubins C library), written out here in the
standard math frame (x = N, y = E, angle from x to y: a clockwise NED turn 'R' is that frame's
'L'); feasibility by walking each returned path and checking that it ends at (p_e, chi_e);
followers' fixed points worked by hand.
"""
import math

import casadi as ca
import numpy as np
import pytest

from gnc_sym.errors import ParameterError
from gnc_sym.guidance import (PathManager, dubins, min_turn_radius, orbit_follower,
                              straight_line_follower)

TWO_PI = 2 * math.pi


def _m(a):
    return a % TWO_PI


def lavalle_lengths(q0, q1, rho):
    """Lengths (m) of the six Dubins words in the math frame (L = counter-clockwise)."""
    dx, dy = q1[0] - q0[0], q1[1] - q0[1]
    d = math.hypot(dx, dy) / rho
    th = _m(math.atan2(dy, dx)) if d > 0 else 0.0
    a, b = _m(q0[2] - th), _m(q1[2] - th)
    sa, sb, ca_, cb, cab = math.sin(a), math.sin(b), math.cos(a), math.cos(b), math.cos(a - b)
    out = {}
    p2 = 2 + d * d - 2 * cab + 2 * d * (sa - sb)                      # LSL
    if p2 >= 0:
        t1 = math.atan2(cb - ca_, d + sa - sb)
        out["LSL"] = _m(t1 - a) + math.sqrt(p2) + _m(b - t1)
    p2 = 2 + d * d - 2 * cab + 2 * d * (sb - sa)                      # RSR
    if p2 >= 0:
        t1 = math.atan2(ca_ - cb, d - sa + sb)
        out["RSR"] = _m(a - t1) + math.sqrt(p2) + _m(t1 - b)
    p2 = -2 + d * d + 2 * cab + 2 * d * (sa + sb)                     # LSR
    if p2 >= 0:
        p = math.sqrt(p2)
        t0 = math.atan2(-ca_ - cb, d + sa + sb) - math.atan2(-2.0, p)
        out["LSR"] = _m(t0 - a) + p + _m(t0 - _m(b))
    p2 = -2 + d * d + 2 * cab - 2 * d * (sa + sb)                     # RSL
    if p2 >= 0:
        p = math.sqrt(p2)
        t0 = math.atan2(ca_ + cb, d - sa - sb) - math.atan2(2.0, p)
        out["RSL"] = _m(a - t0) + p + _m(b - t0)
    c = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8                 # RLR
    if abs(c) <= 1:
        p = _m(TWO_PI - math.acos(c))
        t = _m(a - math.atan2(ca_ - cb, d - sa + sb) + p / 2)
        out["RLR"] = t + p + _m(a - b - t + p)
    c = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8                 # LRL
    if abs(c) <= 1:
        p = _m(TWO_PI - math.acos(c))
        t = _m(-a - math.atan2(ca_ - cb, d + sa - sb) + p / 2)
        out["LRL"] = t + p + _m(_m(b) - a - t + p)
    return {k: v * rho for k, v in out.items()}


_SWAP = str.maketrans("LR", "RL")


def test_dubins_lengths_equal_an_independent_implementation_on_1000_configurations():
    rng = np.random.default_rng(20251217)
    counts = {}
    for _ in range(1000):
        ps, pe = rng.uniform(-400, 400, 2), rng.uniform(-400, 400, 2)
        cs, ce = rng.uniform(-math.pi, math.pi, 2)
        R = rng.uniform(20, 250)
        path = dubins(ps, cs, pe, ce, R)
        ref = lavalle_lengths((ps[0], ps[1], cs), (pe[0], pe[1], ce), R)
        best = min(ref.values())
        assert abs(path.length - best) < 1e-9, (ps, cs, pe, ce, R, path, ref)
        # the same word, NED's clockwise R being the math frame's L
        word = path.type.translate(_SWAP)
        assert abs(ref[word] - best) < 1e-9
        counts[path.type] = counts.get(path.type, 0) + 1
    assert set(counts) >= {"RSR", "LSL", "RSL", "LSR"}
    assert {"RLR", "LRL"} & set(counts)      # close configurations need a CCC path


def test_dubins_path_is_feasible_and_ends_at_the_goal():
    rng = np.random.default_rng(7)
    for _ in range(200):
        ps, pe = rng.uniform(-300, 300, 2), rng.uniform(-300, 300, 2)
        cs, ce = rng.uniform(-math.pi, math.pi, 2)
        R = rng.uniform(30, 150)
        path = dubins(ps, cs, pe, ce, R)
        pts = path.sample(ds=0.5)
        assert np.allclose(pts[0], ps) and np.allclose(pts[-1], pe, atol=1e-6)
        # arc length along the samples equals the length (no jumps)
        steps = np.hypot(*np.diff(pts, axis=0).T)
        assert steps.max() < 0.51
        assert abs(steps.sum() - path.length) < 1e-3 * max(1.0, path.length)
        # last half-plane: at p_e, normal along chi_e
        z, n = path.half_planes[-1]
        assert np.allclose(z[:2], pe) and np.allclose(n[:2], [math.cos(ce), math.sin(ce)])
        # every switching point lies on the path
        for z, _n in path.half_planes:
            assert np.min(np.hypot(*(pts - z[:2]).T)) < 0.3


def test_dubins_hand_cases():
    # straight ahead: the path is the segment
    p = dubins([0, 0], 0.0, [500, 0], 0.0, 50)
    assert p.type in ("RSR", "LSL") and p.length == pytest.approx(500, abs=1e-9)
    # north to a point 2R east heading south: a half circle to the right
    p = dubins([0, 0, -100], 0.0, [0, 100], math.pi, 50)
    assert p.type[0] == "R" and p.length == pytest.approx(math.pi * 50, abs=1e-9)
    assert p.half_planes[0][0][2] == -100          # the start's depth carries through
    d = p.as_dict()
    assert d["type"] == p.type and len(d["half_planes"]) == 3


def test_dubins_bad_input_one_line():
    with pytest.raises(ParameterError, match="'R': must be >= the turn radius the roll limit "
                                             "allows, Vg\\^2/\\(g tan phi_max\\) = 110.3"):
        dubins([0, 0], 0, [500, 0], 0, 50, Vg=25, phi_max=math.radians(30))
    with pytest.raises(ParameterError, match="'R': must be > 0"):
        dubins([0, 0], 0, [500, 0], 0, 0.0)
    with pytest.raises(ParameterError, match="'p_e': must be 2 or 3 finite numbers"):
        dubins([0, 0], 0, [np.nan, 0], 0, 50)
    assert min_turn_radius(25, math.radians(30)) == pytest.approx(625 / (9.81 * math.tan(
        math.radians(30))), rel=1e-12)


# ------------------------------------------------------------------------------- followers
def test_straight_line_follower_by_hand():
    # line through the origin heading east, aircraft 10 m south of it (to the right of the line):
    # e_py = -sin(pi/2) p_n + cos(pi/2) p_e = 10 m, chi_c = pi/2 - chi_inf (2/pi) atan(0.05 * 10)
    chi_c, h_c, e = straight_line_follower([-10.0, 50.0, -100.0], 1.0, [0, 0, -100],
                                           [0, 3, 0], math.radians(60), 0.05)
    assert e == pytest.approx(10.0)
    assert chi_c == pytest.approx(math.pi / 2 - math.radians(60) * 2 / math.pi * math.atan(0.5))
    assert h_c == pytest.approx(100.0)
    # on the line: the command is the line's course, unwrapped near chi
    chi_c, _h, e = straight_line_follower([0.0, 50.0, -100.0], 2 * math.pi + 1.5, [0, 0, -100],
                                          [0, 1, 0], 1.0, 0.05)
    assert e == pytest.approx(0.0) and chi_c == pytest.approx(2 * math.pi + math.pi / 2)
    # a climbing line: h_c from the projection (Beard & McLain eq. 10.5): 100 m along, 10 m up
    _c, h_c, _e = straight_line_follower([100.0, 5.0, 0.0], 0.0, [0, 0, -100], [10, 0, -1],
                                         1.0, 0.05)
    assert h_c == pytest.approx(110.0)
    with pytest.raises(ParameterError, match="'chi_inf': must be in \\(0, pi/2\\]"):
        straight_line_follower([0, 0, 0], 0, [0, 0, 0], [1, 0, 0], 2.0, 0.05)


def test_orbit_follower_by_hand_and_symbolic():
    # on a clockwise orbit of radius 100 around the origin, at the north point: course east
    chi_c, h_c, d = orbit_follower([100.0, 0.0, -50.0], 0.3, [0, 0, -80], 100.0, 1, 2.0)
    assert chi_c == pytest.approx(math.pi / 2) and h_c == 80.0 and d == pytest.approx(0.0)
    # outside (d = 2 rho), counter-clockwise: phi - (pi/2 + atan(k))
    chi_c, _h, d = orbit_follower([200.0, 0.0, 0.0], 0.0, [0, 0, 0], 100.0, -1, 2.0)
    assert chi_c == pytest.approx(-(math.pi / 2 + math.atan(2.0))) and d == pytest.approx(100)
    with pytest.raises(ParameterError, match="'lam': must be \\+1 \\(clockwise\\) or -1"):
        orbit_follower([0, 0, 0], 0, [1, 0, 0], 10.0, 0.5, 1.0)
    x = ca.SX.sym("x", 2)
    chi_c, _h, _d = orbit_follower([x[0], x[1], 0], 0.0, [0, 0, 0], 100.0, 1, 2.0)
    f = ca.Function("f", [x], [chi_c])
    assert float(f([100.0, 0.0])) == pytest.approx(math.pi / 2)


# ------------------------------------------------------------------------------- fillets
def test_fillets_geometry_by_hand():
    # a right angle at (500, 0): north then east, R = 100: the circle centre is (400, 100),
    # tangent points (400, 0) and (500, 100), clockwise
    pm = PathManager.fillets([[0, 0], [500, 0], [500, 600]], 100.0)
    kinds = [s["kind"] for s in pm.segments]
    assert kinds == ["line", "orbit", "line"]
    orb = pm.segments[1]
    assert np.allclose(orb["c"][:2], [400, 100]) and orb["lam"] == 1.0
    assert np.allclose(pm.segments[0]["z"][:2], [400, 0])
    assert np.allclose(orb["z"][:2], [500, 100])
    assert np.allclose(pm.segments[2]["r"][:2], [500, 100])


def test_fillets_bad_input():
    with pytest.raises(ParameterError, match="'waypoints': waypoints 1 and 2 are 50 m apart, closer "
                                             "than the fillets of radius R = 100 m allow"):
        PathManager.fillets([[0, 0], [500, 0], [500, 50]], 100.0)
    with pytest.raises(ParameterError, match="'R': must be >= the turn radius"):
        PathManager.fillets([[0, 0], [500, 0], [500, 600]], 50.0, Vg=25,
                            phi_max=math.radians(30))
    with pytest.raises(ParameterError, match="reverses at waypoint 1"):
        PathManager.fillets([[0, 0], [500, 0], [0, 0]], 50.0)


def test_path_manager_model_switches_by_half_plane():
    pm = PathManager.fillets([[0, 0], [500, 0], [500, 600]], 100.0)
    m = pm.follower_model()
    upd = ca.Function("u", [m.x, m.u, m.p], [m.updates["segment"]])
    y = ca.Function("y", [m.x, m.u, m.p], [m.y])
    pv = m.param_values()
    order = m.input_names
    def inp(pn, pe, h, chi):
        d = {"p_n": pn, "p_e": pe, "h": h, "chi": chi}
        return [d[n] for n in order]
    assert float(upd([0], inp(300, 0, 100, 0), pv)) == 0          # before z1
    assert float(upd([0], inp(401, 0, 100, 0), pv)) == 1          # past z1 = (400, 0)
    assert float(upd([2], inp(500, 900, 100, 1.57), pv)) == 2     # last segment stays
    # on the orbit at 45 deg: chi_c = phi + pi/2, e_path = 0
    c = np.array([400, 100])
    p = c + 100 * np.array([math.cos(-math.pi / 4), math.sin(-math.pi / 4)])
    out = np.array(y([1], inp(p[0], p[1], 100, 0.8), pv)).ravel()
    assert out[0] == pytest.approx(-math.pi / 4 + math.pi / 2) and abs(out[2]) < 1e-9


def _fly(pm, p0, chi0, V=20.0, h=0.05, T=400.0, k_chi=2.0):
    """A point that turns its course towards the follower's command (chi' = k (chi_c - chi)),
    flown through the manager's Model: the segments visited and the final position."""
    m = pm.follower_model(k_path=0.05, k_orbit=3.0)
    upd = ca.Function("u", [m.x, m.u, m.p], [ca.vertcat(*[m.updates[n] for n in m.state_names])])
    y = ca.Function("y", [m.x, m.u, m.p], [m.y])
    pv = m.param_values()
    x = np.zeros(len(m.state_names))
    p, chi = np.array(p0, float), float(chi0)
    visited, track = [0], []
    for _ in range(int(T / h)):
        u = {"p_n": p[0], "p_e": p[1], "h": 100.0, "chi": chi}
        uv = [u[n] for n in m.input_names]
        x = np.array(upd(x, uv, pv)).ravel()
        i = int(round(x[m.state_names.index("segment")]))
        if i != visited[-1]:
            visited.append(i)
        chi_c = float(np.array(y(x, uv, pv)).ravel()[0])
        chi += h * k_chi * (chi_c - chi)
        p += h * V * np.array([math.cos(chi), math.sin(chi)])
        track.append(p.copy())
    return visited, np.array(track)


def test_dubins_manager_flies_a_long_first_arc_in_order():
    # the goal is behind: the first arc of the shortest path is more than a half turn, which
    # starts inside its own end half-plane; the manager waits for the opposite side first
    pe, ce = [-200.0, 0.0], math.pi
    path = dubins([0, 0, -100], 0.0, pe + [-100.0], ce, 100.0)
    assert path.segments[0][1] > math.pi * 100.0
    pm = PathManager.dubins_path([([0, 0, -100], 0.0), ([-200.0, 0.0, -100], ce)], 100.0)
    visited, track = _fly(pm, [0.0, 0.0], 0.0, T=path.length / 20.0 + 30.0)
    assert visited == [0, 1, 2]
    # the flown track passes through the goal and stays near the Dubins path all along
    assert np.min(np.hypot(*(track - np.array(pe)).T)) < 5.0   # course lag of the point
    ref = path.sample(1.0)
    near = [np.min(np.hypot(*(ref - q).T)) for q in track[: int(path.length / 20.0 / 0.05)]]
    assert max(near) < 8.0
    # without the waiting the first switch would come at once: the arc's end half-plane holds
    z, n = path.half_planes[0]
    assert (np.array([0.0, 0.0, -100.0]) - z) @ n >= 0
