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


def xdot_ref(x, dc, c=REF):
    """The prime-system equations of mariner.md in numpy; positive rudder -> starboard."""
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
    ddot = min(max(dcs - delta, -DDMAX), DDMAX)
    return np.array([
        X * (U**2 / L) / m11,
        -(-m33 * F["Y"] + m23 * F["N"]) * (U**2 / L) / det,
        (-m32 * F["Y"] + m22 * F["N"]) * (U**2 / L**2) / det,
        (math.cos(psi) * (U0 / U + u) - math.sin(psi) * vp) * U,
        (math.sin(psi) * (U0 / U + u) + math.cos(psi) * vp) * U,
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
    for k, v in (("K", 0.185), ("T1", 118.0), ("T2", 7.8), ("T3", 18.5)):
        assert abs(nom[k] / v - 1) < 0.01, k
        assert nom["rel_diff"][k] == pytest.approx(nom[k] / v - 1)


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
def _ivp_turn(rudder_deg, degs):
    """Turning circle by scipy solve_ivp (DOP853, tight tolerances) with event location."""
    dc = math.radians(rudder_deg)
    events = [lambda t, x, a=math.radians(d): x[5] - a for d in degs]
    sol = solve_ivp(lambda t, x: xdot_ref(x, dc), (0, 600), np.zeros(7), method="DOP853",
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


def test_turning_circle_imo_verdict_from_the_numbers(tc):
    r = tc[0.1]
    L = REF["L"]
    assert r["imo"]["advance"]["limit"] == pytest.approx(4.5 * L)
    assert r["imo"]["tactical_diameter"]["limit"] == pytest.approx(5 * L)
    for k in ("advance", "tactical_diameter"):
        c = r["imo"][k]
        assert c["pass"] == (r[k] <= c["limit"])
        assert c["margin"] == pytest.approx(c["limit"] - r[k])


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
    assert fit["K"] == pytest.approx(K, rel=1e-3)
    assert fit["T"] == pytest.approx(T, rel=1e-3)
    assert fit["offset"] == pytest.approx(d0, rel=1e-3)
    assert fit["residual_rms"] < 1e-4


@pytest.fixture(scope="module")
def ident():
    return mariner.identify()


def test_identified_high_frequency_gain_close_to_derived(ident, nom):
    assert abs((ident["K"] / ident["T"]) / (nom["K"] / nom["T"]) - 1) < 0.15
    assert ident["residual_deg"] < 3.0
    assert ident["success"]
    # the hull's asymmetry: about a degree of rudder offset
    assert 0.5 < abs(ident["offset_deg"]) < 2.0


def test_identification_reports_separate_K_T_poorly_determined(ident):
    idf = ident["identifiability"]
    assert abs(ident["rel_diff"]["K"]) > 3 * abs(ident["rel_diff"]["K_over_T"])
    assert abs(ident["rel_diff"]["T"]) > 3 * abs(ident["rel_diff"]["K_over_T"])
    assert idf["corr_K_T"] > 0.5
    assert f"{idf['corr_K_T']:.4f}" in idf["statement"]


def test_identification_with_noise_is_seeded():
    a = mariner.identify({"noise_deg": 0.5, "seed": 3, "sides": 1})
    b = mariner.identify({"noise_deg": 0.5, "seed": 3, "sides": 1})
    c = mariner.identify({"noise_deg": 0.5, "seed": 4, "sides": 1})
    assert a["K"] == b["K"] and a["K"] != c["K"]
    assert a["std"]["K"] > 0


# ---------------------------------------------------------------- mission
@pytest.fixture(scope="module")
def miss():
    return mariner.mission()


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
    assert d["Kp"] == pytest.approx(nom["T"] * wn**2 / nom["K"], rel=1e-10)
    assert d["Kd"] == pytest.approx((2 * zeta * wn * nom["T"] - 1) / nom["K"], rel=1e-10)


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
    assert out["published"]["K"] == 0.185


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
