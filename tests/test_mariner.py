"""The Mariner-class vessel: model, derived Nomoto, manoeuvres, identification, mission, CLI.

Independent sources: the prime equations and the coefficient table of
``shared/reference/mariner.md`` typed here once more in numpy (not imported from the model), hand
partial derivatives of them at straight motion, scipy's ``solve_ivp`` with event location for
the manoeuvres, Fossen's published Nomoto data, and the IMO MSC.137(76) formulas.
"""
import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gnc_sym import cli
from gnc_sym.errors import GncError, ParameterError

mariner = pytest.importorskip("gnc_sym.derivations.mariner")
from gnc_sym.models.mariner import mariner as mariner_model  # noqa: E402

# ---------------------------------------------------------------- the reference, typed again
E5 = 1e-5
REF = dict(
    L=160.93, U0=7.7175, m=798 * E5, Iz=39.2 * E5, xG=-0.023,
    Xudot=-42 * E5, Yvdot=-748 * E5, Nvdot=4.646 * E5, Yrdot=-9.354 * E5, Nrdot=-43.8 * E5,
    Xu=-184 * E5, Xuu=-110 * E5, Xuuu=-215 * E5, Xvv=-899 * E5, Xrr=18 * E5, Xdd=-95 * E5,
    Xudd=-190 * E5, Xrv=798 * E5, Xvd=93 * E5, Xuvd=93 * E5,
    Yv=-1160 * E5, Yr=-499 * E5, Yvvv=-8078 * E5, Yvvr=15356 * E5, Yvu=-1160 * E5,
    Yru=-499 * E5, Yd=278 * E5, Yddd=-90 * E5, Yud=556 * E5, Yuud=278 * E5, Yvdd=-4 * E5,
    Yvvd=1190 * E5, Y0=-4 * E5, Y0u=-8 * E5, Y0uu=-4 * E5,
    Nv=-264 * E5, Nr=-166 * E5, Nvvv=1636 * E5, Nvvr=-5483 * E5, Nvu=-264 * E5, Nru=-166 * E5,
    Nd=-139 * E5, Nddd=45 * E5, Nud=-278 * E5, Nuud=-139 * E5, Nvdd=13 * E5, Nvvd=-489 * E5,
    N0=3 * E5, N0u=6 * E5, N0uu=3 * E5,
)
DMAX, DDMAX = math.radians(40), math.radians(5)


def xdot_ref(x, dc, c=REF, T_delta=1.0, V_c=0.0, beta_c=0.0):
    """The prime-system equations of mariner.md in numpy; positive rudder -> starboard.

    With a constant irrotational current (V_c towards beta_c from North) added to the kinematics
    only (Fossen 2021, §10.3) and a servo delta_dot = sat((sat(dc) - delta) / T_delta)."""
    du, v, r, _N, _E, psi, delta = x
    L, U0 = c["L"], c["U0"]
    U = math.sqrt((U0 + du) ** 2 + v ** 2)
    u, vp, rp, d = du / U, v / U, r * L / U, -delta
    X = (c["Xu"] * u + c["Xuu"] * u**2 + c["Xuuu"] * u**3 + c["Xvv"] * vp**2 + c["Xrr"] * rp**2
         + c["Xrv"] * rp * vp + c["Xdd"] * d**2 + c["Xudd"] * u * d**2 + c["Xvd"] * vp * d
         + c["Xuvd"] * u * vp * d)
    F = {}
    for P in "YN":
        F[P] = (c[P + "v"] * vp + c[P + "r"] * rp + c[P + "vvv"] * vp**3 + c[P + "vvr"] * vp**2 * rp
                + c[P + "vu"] * vp * u + c[P + "ru"] * rp * u + c[P + "d"] * d
                + c[P + "ddd"] * d**3 + c[P + "ud"] * u * d + c[P + "uud"] * u**2 * d
                + c[P + "vdd"] * vp * d**2 + c[P + "vvd"] * vp**2 * d
                + c[P + "0"] + c[P + "0u"] * u + c[P + "0uu"] * u**2)
    m11 = c["m"] - c["Xudot"]
    m22, m23 = c["m"] - c["Yvdot"], c["m"] * c["xG"] - c["Yrdot"]
    m32, m33 = c["m"] * c["xG"] - c["Nvdot"], c["Iz"] - c["Nrdot"]
    det = m22 * m33 - m23 * m32
    dcs = min(max(dc, -DMAX), DMAX)
    ddot = min(max((dcs - delta) / T_delta, -DDMAX), DDMAX)
    return np.array([
        X * (U**2 / L) / m11,
        -(-m33 * F["Y"] + m23 * F["N"]) * (U**2 / L) / det,
        (-m32 * F["Y"] + m22 * F["N"]) * (U**2 / L**2) / det,
        (math.cos(psi) * (U0 / U + u) - math.sin(psi) * vp) * U + V_c * math.cos(beta_c),
        (math.sin(psi) * (U0 / U + u) + math.cos(psi) * vp) * U + V_c * math.sin(beta_c),
        rp * U / L,
        ddot,
    ])


def hand_sway_yaw(c=REF):
    """A, b of the sway-yaw subsystem by hand partials at u = v = r = δ = 0 (δ_h = −δ)."""
    L, U0 = c["L"], c["U0"]
    m22, m23 = c["m"] - c["Yvdot"], c["m"] * c["xG"] - c["Yrdot"]
    m32, m33 = c["m"] * c["xG"] - c["Nvdot"], c["Iz"] - c["Nrdot"]
    det = m22 * m33 - m23 * m32
    A = np.array([
        [-(-m33 * c["Yv"] + m23 * c["Nv"]) * U0 / (L * det),
         -(-m33 * c["Yr"] + m23 * c["Nr"]) * U0 / det],
        [(-m32 * c["Yv"] + m22 * c["Nv"]) * U0 / (L**2 * det),
         (-m32 * c["Yr"] + m22 * c["Nr"]) * U0 / (L * det)]])
    b = np.array([-(-m33 * -c["Yd"] + m23 * -c["Nd"]) * U0**2 / (L * det),
                  (-m32 * -c["Yd"] + m22 * -c["Nd"]) * U0**2 / (L**2 * det)])
    return A, b


def nomoto_from(A, b):
    """K, T1, T2, T3 of r/δ = [0 1](sI − A)⁻¹ b via scipy.signal.ss2tf (independent of the code)."""
    from scipy.signal import ss2tf

    num, den = ss2tf(A, b.reshape(2, 1), np.array([[0.0, 1.0]]), np.zeros((1, 1)))
    num = num.ravel()[-2:]
    K = num[1] / den[2]
    T3 = num[0] / num[1]
    T1, T2 = sorted(-1.0 / np.roots(den).real, reverse=True)
    return K, T1, T2, T3


# ---------------------------------------------------------------- fixtures
@pytest.fixture(scope="module", autouse=True)
def _cache(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("GNC_SYM_CACHE", str(tmp_path_factory.mktemp("mariner_cache")))
    yield
    mp.undo()


@pytest.fixture(scope="module")
def nom():
    return mariner.nomoto()


@pytest.fixture(scope="module")
def tc():
    return {h: mariner.turning_circle({"h": h}) for h in (0.1, 0.05)}


@pytest.fixture(scope="module")
def zz():
    return {h: mariner.zigzag({"h": h}) for h in (0.1, 0.05)}


# ---------------------------------------------------------------- model
def test_model_equals_independent_numpy_equations():
    m = mariner_model()
    rng = np.random.default_rng(7)
    for _ in range(20):
        x = np.r_[rng.uniform(-1, 0.5), rng.uniform(-1, 1), rng.uniform(-0.02, 0.02),
                  rng.uniform(-1e3, 1e3, 2), rng.uniform(-4, 4), rng.uniform(-0.7, 0.7)]
        dc = rng.uniform(-0.9, 0.9)
        np.testing.assert_allclose(m.xdot(x, [dc]), xdot_ref(x, dc), rtol=1e-12, atol=1e-15)


def test_model_with_a_current_and_a_slow_servo_equals_independent_equations():
    """V_c != 0, beta_c and T_delta != 1: the current terms of the kinematics and the servo's
    division by T_delta (commands near delta, so the rate limit does not hide the division)."""
    m = mariner_model()
    rng = np.random.default_rng(11)
    for _ in range(30):
        x = np.r_[rng.uniform(-1, 0.5), rng.uniform(-1, 1), rng.uniform(-0.02, 0.02),
                  rng.uniform(-1e3, 1e3, 2), rng.uniform(-4, 4), rng.uniform(-0.6, 0.6)]
        dc = x[6] + rng.uniform(-0.04, 0.04)
        q = {"V_c": rng.uniform(0.2, 2.0), "beta_c": rng.uniform(-math.pi, math.pi),
             "T_delta": rng.uniform(0.3, 4.0)}
        want = xdot_ref(x, dc, **q)
        assert abs(want[6]) < DDMAX   # the servo is not rate limited here
        np.testing.assert_allclose(m.xdot(x, [dc], params=q), want, rtol=1e-12, atol=1e-15)
    # by hand: at rest on course North, a 1 m/s current towards the East adds exactly (0, 1)
    x = np.zeros(7)
    got = m.xdot(x, [0.0], params={"V_c": 1.0, "beta_c": math.pi / 2})
    assert got[3] == pytest.approx(REF["U0"], abs=1e-12) and got[4] == pytest.approx(1.0)
    # and a servo of T = 4 s closes a 2 deg error at 0.5 deg/s (unsaturated)
    x[6] = math.radians(1.0)
    got = m.xdot(x, [math.radians(3.0)], params={"T_delta": 4.0})
    assert got[6] == pytest.approx(math.radians(0.5), rel=1e-12)


def test_positive_rudder_turns_to_starboard():
    m = mariner_model()
    # with the rudder deflected to +10 deg the yaw acceleration is positive (psi increasing)
    x = np.zeros(7)
    x[6] = math.radians(10)
    assert m.xdot(x, [x[6]])[2] > 0


def test_rudder_limits_are_in_the_model():
    m = mariner_model()
    x = np.zeros(7)
    assert m.xdot(x, [math.radians(30)])[6] == pytest.approx(math.radians(5))   # rate limit
    x[6] = math.radians(40)
    assert m.xdot(x, [math.radians(60)])[6] == pytest.approx(0.0, abs=1e-15)    # saturation
    x[6] = math.radians(39.5)
    assert m.xdot(x, [math.radians(60)])[6] == pytest.approx(math.radians(0.5))  # servo, T = 1 s


# ---------------------------------------------------------------- Nomoto
def test_derived_sway_yaw_equals_hand_partials(nom):
    A, b = hand_sway_yaw()
    np.testing.assert_allclose(nom["A"], A, rtol=1e-12)
    np.testing.assert_allclose(nom["b"], b, rtol=1e-12)


def test_derived_nomoto_equals_independent_transfer_function(nom):
    K, T1, T2, T3 = nomoto_from(*hand_sway_yaw())
    for k, v in zip(("K", "T1", "T2", "T3"), (K, T1, T2, T3)):
        assert nom[k] == pytest.approx(v, rel=1e-10)
    assert nom["T"] == pytest.approx(T1 + T2 - T3, rel=1e-12)
    assert nom["check"] < 1e-10   # the SymPy expressions give the same numbers


def test_derived_nomoto_equals_the_hand_transfer_function_at_points(nom):
    """The printed G(s) (8 digits) at s = 0, 0.01, 0.2: K (1 + T3 s) / ((1 + T1 s)(1 + T2 s))
    from the hand partials through scipy's ss2tf."""
    G = nom["transfer_function"]
    (s_,) = G.free_symbols
    K, T1, T2, T3 = nomoto_from(*hand_sway_yaw())
    for sv in (0.0, 0.01, 0.2):
        want = K * (1 + T3 * sv) / ((1 + T1 * sv) * (1 + T2 * sv))
        assert float(G.subs(s_, sv)) == pytest.approx(want, rel=1e-6)


def test_derived_nomoto_matches_finite_differences_of_the_numpy_model(nom):
    eps = 1e-6
    cols = []
    for i in (1, 2, 6):
        e = np.zeros(7)
        e[i] = eps
        cols.append((xdot_ref(e, e[6]) - xdot_ref(-e, -e[6])) / (2 * eps))
    J = np.array(cols).T
    # the command follows delta here (dc = delta): the servo row is not used
    np.testing.assert_allclose(nom["A"], J[[1, 2]][:, :2], rtol=1e-6)
    np.testing.assert_allclose(nom["b"], J[[1, 2], 2], rtol=1e-6)


def test_derived_nomoto_within_one_percent_of_published(nom):
    ind = dict(zip(("K", "T1", "T2", "T3"), nomoto_from(*hand_sway_yaw())))
    for k, v in (("K", 0.185), ("T1", 118.0), ("T2", 7.8), ("T3", 18.5)):
        assert abs(ind[k] / v - 1) < 0.01, k
        assert nom["rel_diff"][k] == pytest.approx(ind[k] / v - 1, abs=1e-9)


def test_symbolic_gain_is_the_textbook_closed_form():
    import sympy

    s = mariner.nomoto_symbolic()
    S = s["symbols"]
    K = S["U0"] * (S["Nd"] * S["Yv"] - S["Nv"] * S["Yd"]) / (S["L"] * (S["Nr"] * S["Yv"]
                                                                        - S["Nv"] * S["Yr"]))
    assert sympy.simplify(s["K"] - K) == 0


def test_nomoto_scales_with_speed_as_the_prime_system_says(nom):
    slow = mariner.nomoto({"U0": 5.0})
    q = 5.0 / REF["U0"]
    assert slow["K"] == pytest.approx(nom["K"] * q, rel=1e-10)
    for k in ("T1", "T2", "T3"):
        assert slow[k] == pytest.approx(nom[k] / q, rel=1e-10)


# ---------------------------------------------------------------- manoeuvres
def _ivp_turn(rudder_deg, degs, **q):
    """Turning circle by scipy solve_ivp (DOP853, tight tolerances) with event location."""
    dc = math.radians(rudder_deg)
    events = [lambda t, x, a=math.radians(d): x[5] - a for d in degs]
    sol = solve_ivp(lambda t, x: xdot_ref(x, dc, **q), (0, 600), np.zeros(7), method="DOP853",
                    rtol=1e-11, atol=1e-11, events=events, max_step=0.5)
    return [sol.y_events[i][0] for i in range(len(degs))]


def test_turning_circle_equals_an_independent_integration(tc):
    x90, x180 = _ivp_turn(35.0, (90.0, 180.0))
    r = tc[0.1]
    assert r["advance"] == pytest.approx(x90[3], rel=1e-4)
    assert r["transfer"] == pytest.approx(x90[4], rel=1e-4)
    assert r["tactical_diameter"] == pytest.approx(x180[4], rel=1e-4)
    assert r["transfer"] > 0   # starboard turn


def test_turning_circle_independent_of_step_size(tc):
    for k in ("advance", "transfer", "tactical_diameter", "steady_radius"):
        assert abs(tc[0.05][k] / tc[0.1][k] - 1) < 1e-3, k


def test_steady_radius_equals_a_circle_fitted_to_the_track(tc):
    r = tc[0.1]
    assert r["steady_radius"] == pytest.approx(r["steady_radius_fit"], rel=1e-4)


def test_steady_radius_and_its_circle_fit_equal_the_independent_turn(tc):
    """R = U/|r| at the 720 deg event of solve_ivp; the circle fitted to the last half of the
    run (by time, from halfway between the 180 and 720 deg events) is that steady circle to
    2e-6 (a fit that starts at the 180 deg event, in the transient, is 1.6e-5 off)."""
    ev = lambda t, x: x[5] - math.radians(720.0)  # noqa: E731
    ev.terminal = True
    sol = solve_ivp(lambda t, x: xdot_ref(x, math.radians(35.0)), (0, 2000), np.zeros(7),
                    method="DOP853", rtol=1e-11, atol=1e-11, events=[ev], max_step=0.5)
    x = sol.y_events[0][0]
    R = math.hypot(REF["U0"] + x[0], x[1]) / abs(x[2])
    r = tc[0.1]
    assert r["times"]["end"] == pytest.approx(sol.t_events[0][0], abs=1e-5)
    assert r["steady_radius"] == pytest.approx(R, rel=1e-7)
    assert r["steady_radius_fit"] == pytest.approx(R, rel=2e-6)


def test_turning_circle_imo_verdict_from_the_numbers(tc):
    """Limits from L (4.5 L, 5 L), the value, margin and verdict from the independent
    integration's advance and tactical diameter (not from the result's own numbers)."""
    r = tc[0.1]
    L = REF["L"]
    x90, x180 = _ivp_turn(35.0, (90.0, 180.0))
    for k, limit, value in (("advance", 4.5 * L, x90[3]), ("tactical_diameter", 5 * L, x180[4])):
        c = r["imo"][k]
        assert c["limit"] == pytest.approx(limit, rel=1e-12)
        assert c["value"] == pytest.approx(value, rel=1e-4)
        assert c["margin"] == pytest.approx(limit - value, abs=1e-4 * value)
        assert c["pass"] is bool(value <= limit) and c["applies"] is True
    # at 20 deg the standard does not apply (its rudder is 35 deg)
    assert mariner.turning_circle({"rudder_deg": 20.0})["imo"]["advance"]["applies"] is False


def _ivp_zigzag(rudder_deg, heading_deg):
    """10/10-type zig-zag by solve_ivp: reversal events at ±heading, extrema at r = 0."""
    a, d = math.radians(heading_deg), math.radians(rudder_deg)
    x, t0, psi_ext = np.zeros(7), 0.0, []
    for leg, sign in enumerate((1.0, -1.0, 1.0)):
        ev_rev = lambda t, x, s=sign: s * x[5] - a  # noqa: E731
        ev_rev.terminal, ev_rev.direction = True, 1
        ev_ext = lambda t, x: x[2]  # noqa: E731
        sol = solve_ivp(lambda t, x, s=sign: xdot_ref(x, s * d), (t0, t0 + 2000), x,
                        method="DOP853", rtol=1e-11, atol=1e-11, max_step=0.5,
                        events=[ev_rev, ev_ext])
        if leg > 0:
            psi_ext.append(sol.y_events[1][0][5])
        if leg == 2:
            break
        x, t0 = sol.y_events[0][0], sol.t_events[0][0]
    return math.degrees(psi_ext[0]) - heading_deg, -heading_deg - math.degrees(psi_ext[1])


def _ivp_zigzag_full(rudder_deg, heading_deg, **q):
    """The zig-zag by solve_ivp with the distance run s (s' = sqrt((U0 + u)^2 + v^2)) as an
    eighth state: reversal instants and states, the peaks (r = 0) after each reversal."""
    a, d = math.radians(heading_deg), math.radians(rudder_deg)

    def rhs(z, s):
        x = z[:7]
        return np.r_[xdot_ref(x, s * d, **q), math.hypot(REF["U0"] + x[0], x[1])]

    z, t0, out = np.zeros(8), 0.0, {"rev": [], "peak": []}
    for leg, sign in enumerate((1.0, -1.0, 1.0)):
        ev_rev = lambda t, z, s=sign: s * z[5] - a  # noqa: E731
        ev_rev.terminal, ev_rev.direction = True, 1
        ev_ext = lambda t, z: z[2]  # noqa: E731
        sol = solve_ivp(lambda t, z, s=sign: rhs(z, s), (t0, t0 + 2000), z, method="DOP853",
                        rtol=1e-12,
                        atol=1e-12, max_step=0.5, events=[ev_rev, ev_ext])
        if leg > 0:
            out["peak"].append((sol.t_events[1][0], sol.y_events[1][0]))
        if leg == 2:
            break
        z, t0 = sol.y_events[0][0], sol.t_events[0][0]
        out["rev"].append((t0, z.copy()))
    return out


@pytest.fixture(scope="module")
def zz_ref():
    return _ivp_zigzag_full(10.0, 10.0)


def test_zigzag_first_reversal_distance_equals_an_independent_integral(zz, zz_ref):
    """The distance run to the first rudder reversal (IMO's initial turning ability) against the
    integral of the speed through the water, located by solve_ivp's event (not within 10 %)."""
    t1, z1 = zz_ref["rev"][0]
    r = zz[0.1]
    assert r["reversal_times"][0] == pytest.approx(t1, abs=1e-6)
    assert r["initial_turning_distance"] == pytest.approx(z1[7], rel=2e-7)
    assert r["imo"]["initial_turning"]["value"] == pytest.approx(z1[7], rel=2e-7)
    assert r["imo"]["initial_turning"]["pass"] is bool(z1[7] <= 2.5 * REF["L"])


def test_zigzag_state_at_each_overshoot_peak(zz, zz_ref):
    """At a heading extremum the yaw rate is zero, and the whole state there (time, heading,
    position, rudder) is that of the independent integration's r = 0 event."""
    peaks = zz[0.1].data["peaks"]
    assert len(peaks) == 2
    for (t, x), (t_ref, z_ref) in zip(peaks, zz_ref["peak"]):
        assert abs(x[2]) < 1e-10                      # r = 0 at the peak
        assert t == pytest.approx(t_ref, abs=1e-6)
        np.testing.assert_allclose(x[[3, 4]], z_ref[[3, 4]], rtol=0, atol=1e-5)   # m
        assert x[5] == pytest.approx(z_ref[5], abs=1e-9)                          # rad
        assert x[6] == pytest.approx(z_ref[6], abs=1e-10)                         # rudder
    assert zz[0.1]["first_overshoot_time"] == pytest.approx(zz_ref["peak"][0][0], abs=1e-6)
    assert zz[0.1]["second_overshoot_time"] == pytest.approx(zz_ref["peak"][1][0], abs=1e-6)


def test_zigzag_with_a_slow_servo_equals_an_independent_integration():
    """T_delta = 3 s (the default 1 s hides a servo that ignores or multiplies by T_delta)."""
    ref = _ivp_zigzag_full(10.0, 10.0, T_delta=3.0)
    r = mariner.zigzag({"T_delta": 3.0})
    a = math.radians(10.0)
    assert r["first_overshoot_deg"] == pytest.approx(math.degrees(ref["peak"][0][1][5] - a),
                                                     abs=1e-3)
    assert r["second_overshoot_deg"] == pytest.approx(math.degrees(-a - ref["peak"][1][1][5]),
                                                      abs=1e-3)
    for got, (t, _z) in zip(r["reversal_times"], ref["rev"]):
        assert got == pytest.approx(t, abs=1e-6)
    assert r["initial_turning_distance"] == pytest.approx(ref["rev"][0][1][7], rel=2e-7)
    for (t, x), (t_ref, z_ref) in zip(r.data["peaks"], ref["peak"]):
        assert abs(x[2]) < 1e-10 and t == pytest.approx(t_ref, abs=1e-6)


def test_turning_circle_with_a_slow_servo_equals_an_independent_integration():
    x90, x180 = _ivp_turn(35.0, (90.0, 180.0), T_delta=2.5)
    r = mariner.turning_circle({"T_delta": 2.5})
    assert r["advance"] == pytest.approx(x90[3], rel=1e-6)
    assert r["transfer"] == pytest.approx(x90[4], rel=1e-6)
    assert r["tactical_diameter"] == pytest.approx(x180[4], rel=1e-6)


def test_zigzag_equals_an_independent_integration(zz):
    ov1, ov2 = _ivp_zigzag(10.0, 10.0)
    assert zz[0.1]["first_overshoot_deg"] == pytest.approx(ov1, abs=1e-3)
    assert zz[0.1]["second_overshoot_deg"] == pytest.approx(ov2, abs=1e-3)


def test_zigzag_overshoots_independent_of_step_size(zz):
    for k in ("first_overshoot_deg", "second_overshoot_deg"):
        assert abs(zz[0.05][k] - zz[0.1][k]) < 0.05, k
    for a, b in zip(zz[0.05]["reversal_times"], zz[0.1]["reversal_times"]):
        assert abs(a - b) < 1e-3


def test_imo_zigzag_limits_by_length_over_speed():
    assert mariner.imo_zigzag_limits(50.0, 10.0) == (10.0, 25.0)       # L/U = 5 s
    assert mariner.imo_zigzag_limits(400.0, 10.0) == (20.0, 40.0)      # L/U = 40 s
    assert mariner.imo_zigzag_limits(200.0, 10.0) == pytest.approx((15.0, 32.5))


def test_zigzag_imo_criteria(zz):
    r = zz[0.1]
    lu = REF["L"] / REF["U0"]
    assert r["imo"]["first_overshoot"]["limit"] == pytest.approx(5 + 0.5 * lu)
    assert r["imo"]["second_overshoot"]["limit"] == pytest.approx(17.5 + 0.75 * lu)
    c = r["imo"]["initial_turning"]
    assert c["limit"] == pytest.approx(2.5 * REF["L"])
    # distance run by the first reversal: at most U0 times its instant (the ship slows)
    assert 0.9 * REF["U0"] * r["reversal_times"][0] < c["value"] <= REF["U0"] * r[
        "reversal_times"][0]
    assert c["applies"] is True and c["unit"] == "m"
    # the overshoot criteria apply to the 10/10 zig-zag; value, margin and verdict from the
    # independent integration's overshoots
    ov = _ivp_zigzag(10.0, 10.0)
    for key, value, limit in (("first_overshoot", ov[0], 5 + 0.5 * lu),
                              ("second_overshoot", ov[1], 17.5 + 0.75 * lu)):
        c = r["imo"][key]
        assert c["applies"] is True and c["unit"] == "deg"
        assert c["value"] == pytest.approx(value, abs=1e-3)
        assert c["margin"] == pytest.approx(limit - value, abs=1e-3)
        assert c["pass"] is bool(value <= limit)


# ---------------------------------------------------------------- identification
def test_fit_recovers_a_first_order_nomoto_model():
    K, T, d0 = 0.07, 40.0, math.radians(1.5)
    t = np.arange(0.0, 300.0, 1.0)
    delta = np.where((t // 60) % 2 == 0, 0.17, -0.17)
    delta = np.convolve(delta, np.ones(3) / 3, mode="same")  # not a pure step
    dfun = lambda tt: np.interp(tt, t, delta)  # noqa: E731
    sol = solve_ivp(lambda tt, z: [z[1], (K * (dfun(tt) + d0) - z[1]) / T], (0, t[-1]),
                    [0.0, 0.0], t_eval=t, rtol=1e-11, atol=1e-12, max_step=0.25)
    fit = mariner.fit_nomoto([(t, sol.y[0], delta)])
    # the fit's RK4 with the rudder linear between samples is the exact model to (h/T)^4: the
    # parameters come back to 1e-8 (a step that read the rudder at the wrong end: 1 %)
    assert fit["K"] == pytest.approx(K, rel=1e-6)
    assert fit["T"] == pytest.approx(T, rel=1e-6)
    assert fit["offset"] == pytest.approx(d0, rel=1e-6)
    assert fit["residual_rms"] < 1e-6


@pytest.fixture(scope="module")
def ident():
    return mariner.identify()


def _nomoto_heading(theta, t, delta):
    """Heading of T r' + r = K (delta + d0), psi' = r from rest, delta linear between samples
    (solve_ivp, an integration independent of the fit's RK4 map)."""
    K, T, d0 = theta
    sol = solve_ivp(lambda tt, z: [z[1], (K * (np.interp(tt, t, delta) + d0) - z[1]) / T],
                    (t[0], t[-1]), [0.0, 0.0], t_eval=t, method="DOP853", rtol=1e-11,
                    atol=1e-13, max_step=float(t[1] - t[0]))
    return sol.y[0]


def _gauss_newton(trials, theta):
    """At theta (K, T, d0): the heading residuals of the trial records by solve_ivp, their
    central-difference Jacobian, Ljung's (§9.3) covariance sigma^2 (J^T J)^-1 with
    sigma^2 = RSS/(n - 3), and the Gauss-Newton step -(J^T J)^-1 J^T r (zero at a minimum)."""
    def res(th):
        return np.concatenate([tr["psi_meas"][1:] - _nomoto_heading(th, tr["t"], tr["delta"])[1:]
                               for tr in trials])

    th = np.asarray(theta, float)
    r0 = res(th)
    J = np.empty((r0.size, 3))
    for i in range(3):
        e = np.zeros(3)
        e[i] = 1e-5 * abs(th[i])
        J[:, i] = -(res(th + e) - res(th - e)) / (2 * e[i])      # d(model)/d(theta)
    JtJ = J.T @ J
    cov = float(r0 @ r0) / (r0.size - 3) * np.linalg.inv(JtJ)
    step = np.linalg.solve(JtJ, J.T @ r0)
    return {"rms": math.sqrt(float(r0 @ r0) / r0.size), "std": np.sqrt(np.diag(cov)),
            "cov": cov, "step": step}


def _check_fit(result, trials):
    """The identified (K, T, d0) minimises the independently computed residual (its Gauss-Newton
    step is a small fraction of the standard deviation) and the reported RMS, std and K/T std are
    the independent ones at that point."""
    th = np.array([result["K"], result["T"], math.radians(result["offset_deg"])])
    gn = _gauss_newton(trials, th)
    std = gn["std"]
    # the fit integrates by RK4 at the 1 s sampling interval, this check exactly: their optima
    # differ by 1-4 % of a standard deviation (a wrong fit would be many away)
    assert np.all(np.abs(gn["step"]) < 0.1 * std), (gn["step"], std)
    assert result["residual_deg"] == pytest.approx(math.degrees(gn["rms"]), rel=1e-6)
    assert result["std"]["K"] == pytest.approx(std[0], rel=1e-3)
    assert result["std"]["T"] == pytest.approx(std[1], rel=1e-3)
    assert result["std"]["offset_deg"] == pytest.approx(math.degrees(std[2]), rel=1e-3)
    g = np.array([1 / th[1], -th[0] / th[1] ** 2, 0.0])
    assert result["K_over_T_std"] == pytest.approx(math.sqrt(g @ gn["cov"] @ g), rel=1e-3)
    assert result["identifiability"]["corr_K_T"] == pytest.approx(
        gn["cov"][0, 1] / (std[0] * std[1]), abs=5e-4)
    return th


def test_identified_model_and_its_standard_deviations_equal_an_independent_fit(ident):
    """K, T, offset minimise the residual of an independent integration of the trial records, and
    their standard deviations (and that of K/T) are its finite-difference Gauss-Newton ones."""
    trials = ident.data["trials"]
    assert [tr["first"] for tr in trials] == ["starboard", "port"]
    assert ident["success"]
    th = _check_fit(ident, trials)
    # the physics: the hull's asymmetry is about a degree of rudder offset, and the derived model
    # (by hand partials, not the fit) has a K/T near the identified one
    K, T1, T2, T3 = nomoto_from(*hand_sway_yaw())
    assert abs((th[0] / th[1]) / (K / (T1 + T2 - T3)) - 1) < 0.15
    assert 0.5 < abs(math.degrees(th[2])) < 2.0


def test_identified_relative_errors_are_against_the_derived_nomoto(ident, nom):
    """K_rel_error = K_identified / K_derived - 1 (and T), with the derived model of test
    ``nom`` (default parameters for both)."""
    idf = ident["identifiability"]
    assert idf["K_rel_error"] == pytest.approx(ident["K"] / nom["K"] - 1, rel=1e-9, abs=1e-12)
    assert idf["T_rel_error"] == pytest.approx(ident["T"] / nom["T"] - 1, rel=1e-9, abs=1e-12)
    assert f"{100 * (ident['K'] / nom['K'] - 1):+.1f} %" in idf["statement"]
    kt = nom["K"] / nom["T"]
    assert ident["derived"] == pytest.approx({"K": nom["K"], "T": nom["T"], "K_over_T": kt},
                                             rel=1e-12)
    assert ident["K_over_T"] == pytest.approx(ident["K"] / ident["T"], rel=1e-12)
    assert ident["rel_diff"] == pytest.approx({"K": ident["K"] / nom["K"] - 1,
                                               "T": ident["T"] / nom["T"] - 1,
                                               "K_over_T": ident["K"] / ident["T"] / kt - 1},
                                              rel=1e-9, abs=1e-12)


def test_identification_reports_separate_K_T_poorly_determined(ident):
    idf = ident["identifiability"]
    assert abs(ident["rel_diff"]["K"]) > 3 * abs(ident["rel_diff"]["K_over_T"])
    assert abs(ident["rel_diff"]["T"]) > 3 * abs(ident["rel_diff"]["K_over_T"])
    assert idf["corr_K_T"] > 0.5
    assert f"{idf['corr_K_T']:.4f}" in idf["statement"]


def assert_one_noise_stream(trials, seed, sigma):
    """The heading noise of two zig-zag trials is numpy's default_rng(seed) stream times sigma,
    drawn in turn (the second trial continues the first), and zero at each execute point;
    returns the two noise sequences."""
    n0, n1 = trials[0]["t"].size, trials[1]["t"].size
    z = np.random.default_rng(seed).standard_normal(n0 + n1) * sigma
    z0, z1 = z[:n0].copy(), z[n0:].copy()
    z0[0] = z1[0] = 0.0
    for tr, want in zip(trials, (z0, z1)):
        np.testing.assert_allclose(tr["psi_meas"] - tr["psi"], want, rtol=0, atol=1e-12)
    return z0, z1


def test_identification_noise_is_numpys_seeded_stream_and_differs_between_trials():
    """The heading noise of the two trials is one stream of default_rng(seed), drawn in turn:
    the port-first trial continues the starboard-first one (not a second copy of it), the
    execute point is noise-free, and the noisy fit's std equals the independent one."""
    sigma = math.radians(0.5)
    a = mariner.identify({"noise_deg": 0.5, "seed": 3})
    z0, z1 = assert_one_noise_stream(a.data["trials"], 3, sigma)
    m = min(z0.size, z1.size)
    assert np.max(np.abs(z0[1:m] - z1[1:m])) > sigma
    _check_fit(a, a.data["trials"])
    c = mariner.identify({"noise_deg": 0.5, "seed": 4, "sides": 1})
    z4 = np.random.default_rng(4).standard_normal(c.data["trials"][0]["t"].size) * sigma
    z4[0] = 0.0
    np.testing.assert_allclose(c.data["trials"][0]["psi_meas"] - c.data["trials"][0]["psi"], z4,
                               rtol=0, atol=1e-12)


# ---------------------------------------------------------------- mission
@pytest.fixture(scope="module")
def miss():
    return mariner.mission()


def test_mission_cross_track_statistics_are_those_of_its_track(miss):
    """RMS and maximum of the cross-track error over the flown track (the definitions)."""
    for key, name in (("nonlinear", "derived"), ("linear", "linear")):
        y = np.asarray(miss.data[name]["y_e"], float)
        s = miss[key]
        assert s["rms_cross_track"] == pytest.approx(math.sqrt(np.mean(y ** 2)), rel=1e-12)
        assert s["max_cross_track"] == pytest.approx(np.max(np.abs(y)), rel=1e-12)
        assert 0 < s["rms_cross_track"] < s["max_cross_track"]


def test_mission_reaches_every_waypoint_on_the_nonlinear_ship(miss):
    s = miss["nonlinear"]
    assert s["waypoints_total"] == len(mariner.MISSION_WAYPOINTS_L) - 1
    assert s["waypoints_reached"] == s["waypoints_total"] and s["finished"]
    assert miss["linear"]["waypoints_reached"] == s["waypoints_total"]
    assert s["max_abs_rudder_deg"] <= 35.0 + 1e-9


def test_mission_gains_are_problem1_pole_placement(miss, nom):
    d = miss["design"]
    zeta, wb = 1.0, 0.05
    wn = wb / math.sqrt(1 - 2 * zeta**2 + math.sqrt(4 * zeta**4 - 4 * zeta**2 + 2))
    K, T1, T2, T3 = nomoto_from(*hand_sway_yaw())   # the independent Nomoto model
    T = T1 + T2 - T3
    assert d["Kp"] == pytest.approx(T * wn**2 / K, rel=1e-9)
    assert d["Kd"] == pytest.approx((2 * zeta * wn * T - 1) / K, rel=1e-9)


def test_mission_current_direction_is_in_degrees_towards_from_north():
    """beta_c_deg = 30 sets the drift (V_c cos 30 deg, V_c sin 30 deg): the track minus the
    integral of the velocity through the water (trapezoid on the stored states) over the time."""
    Vc = 1.2
    res = mariner.mission({"V_c": Vc, "beta_c_deg": 30.0}, steps=3000).data["derived"]["res"]
    t, u, v, psi = res.t, res["u"], res["v"], res["psi"]
    U0 = REF["U0"]
    n_dot = np.cos(psi) * (U0 + u) - np.sin(psi) * v
    e_dot = np.sin(psi) * (U0 + u) + np.cos(psi) * v

    def trapz(y):
        return float(np.sum(np.diff(t) * (y[1:] + y[:-1]) / 2))

    T = t[-1] - t[0]
    drift = ((res["N"][-1] - res["N"][0] - trapz(n_dot)) / T,
             (res["E"][-1] - res["E"][0] - trapz(e_dot)) / T)
    assert drift == pytest.approx((Vc * math.cos(math.radians(30)),
                                   Vc * math.sin(math.radians(30))), abs=2e-3)


def test_mission_legs_are_several_ship_lengths():
    wps = np.asarray(mariner.MISSION_WAYPOINTS_L)
    assert np.min(np.hypot(*np.diff(wps, axis=0).T)) >= 5


# ---------------------------------------------------------------- CLI
def _json(capsys, argv):
    assert cli.main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_cli_nomoto_keys(capsys):
    out = _json(capsys, ["nomoto", "--vessel", "mariner", "--json"])["nomoto"]
    assert {"K", "T1", "T2", "T3", "T", "A", "b", "published"} <= set(out)
    assert np.shape(out["A"]) == (2, 2) and len(out["b"]) == 2
    # the numbers, against the hand partials (not the module's published table)
    A, b = hand_sway_yaw()
    np.testing.assert_allclose(out["A"], A, rtol=1e-12)
    np.testing.assert_allclose(out["b"], b, rtol=1e-12)
    K, T1, T2, T3 = nomoto_from(A, b)
    assert out["K"] == pytest.approx(K, rel=1e-10) and out["T"] == pytest.approx(T1 + T2 - T3,
                                                                                rel=1e-10)


def test_cli_manoeuvre_keys(capsys, tmp_path):
    out = _json(capsys, ["manoeuvre", "turning-circle", "--vessel", "mariner", "--set",
                         "rudder_deg=35", "--plots", str(tmp_path / "tc"), "--json"])
    tcj = out["turning-circle"]
    assert {"advance", "transfer", "tactical_diameter", "steady_radius", "imo"} <= set(tcj)
    assert (tmp_path / "tc" / "turning_circle.png").stat().st_size > 0
    out = _json(capsys, ["manoeuvre", "zigzag", "--vessel", "mariner", "--set", "rudder_deg=20",
                         "--set", "heading_deg=20", "--json"])["zigzag"]
    assert {"first_overshoot_deg", "second_overshoot_deg", "imo"} <= set(out)
    assert out["imo"]["first_overshoot"]["limit"] == 25.0


def test_cli_identify_keys(capsys):
    out = _json(capsys, ["identify", "nomoto", "--vessel", "mariner", "--set", "sides=1",
                         "--set", "reversals=2", "--json"])["identify"]
    assert {"K", "T", "offset_deg", "residual_deg", "std"} <= set(out)


def test_cli_simulate_refuses_existing_csv(capsys, tmp_path):
    f = tmp_path / "track.csv"
    f.write_text("keep")
    assert cli.main(["simulate", "mariner-waypoints", "--out", str(f)]) == 2
    assert "exists" in capsys.readouterr().err
    assert f.read_text() == "keep"


@pytest.mark.parametrize("argv, name", [
    (["nomoto", "--vessel", "titanic"], "vessel"),
    (["nomoto", "--set", "U0=0"], "U0"),
    (["nomoto", "--set", "U0=-3"], "U0"),
    (["manoeuvre", "turning-circle", "--set", "rudder_deg=0"], "rudder_deg"),
    (["manoeuvre", "turning-circle", "--set", "rudder_deg=41"], "rudder_deg"),
    (["manoeuvre", "zigzag", "--set", "heading_deg=0"], "heading_deg"),
    (["manoeuvre", "zigzag", "--set", "colour=3"], "colour"),
    (["identify", "nomoto", "--set", "seed=1.5"], "seed"),
    (["simulate", "mariner-waypoints", "--set", "U0=0"], "U0"),
])
def test_cli_bad_input_is_one_line_naming_the_parameter(capsys, tmp_path, argv, name):
    plots = tmp_path / "figs"
    extra = ["--plots", str(plots)] if argv[0] in ("manoeuvre", "identify") else []
    assert cli.main(argv + extra) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"'{name}'" in err
    assert not plots.exists()   # refused before any write


def test_zigzag_heading_never_reached_is_refused():
    # 1 deg of rudder to port does not beat the hull's asymmetry (about 1.1 deg to starboard):
    # the ship never comes back to -5 deg
    with pytest.raises(ParameterError, match="heading_deg"):
        mariner.zigzag({"rudder_deg": 1.0, "heading_deg": 5.0})
    with pytest.raises(GncError):
        mariner.vessel("titanic")
