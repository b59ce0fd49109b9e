"""derivations/mariner.py: fast tests for the Mariner study's mutation session (docs/testing.md).

The refusals decided before any computation, against the rules worked by hand (the rudder limit
of 40 deg, its reach time rudder/rate + 4 T_delta, the integer rules, the IMO limits by L/U); and
cheap versions of the slow identification and mission tests of tests/test_mariner.py (two
2-reversal trials, the mission at h = 0.5 s), against its independent references: the equations
typed again in numpy, the hand partials through scipy's ss2tf, solve_ivp zig-zags, a
Gauss-Newton on solve_ivp, a numpy RK4 of the autopilot loop. The manoeuvres themselves are
checked against solve_ivp in tests/test_mariner.py.
"""
import math

import pytest

from gnc_sym.errors import ParameterError

mariner = pytest.importorskip("gnc_sym.derivations.mariner")


def test_rudder_up_to_the_40_degree_limit_is_accepted_and_beyond_refused():
    own, mp = mariner.check_params("turning-circle", {"rudder_deg": 40.0})
    assert own == {"rudder_deg": 40.0, "h": 0.1} and mp == {}
    for bad in (40.001, 0.0, -5.0):
        with pytest.raises(ParameterError, match="parameter 'rudder_deg'"):
            mariner.check_params("turning-circle", {"rudder_deg": bad})
    # the limit follows the model's delta_max (in rad): 30 deg
    with pytest.raises(ParameterError, match="must be in \\(0, 30\\] deg"):
        mariner.check_params("turning-circle", {"rudder_deg": 31.0,
                                                "delta_max": math.radians(30.0)})
    own, mp = mariner.check_params("turning-circle", {"rudder_deg": 30.0,
                                                      "delta_max": math.radians(30.0)})
    assert mp == {"delta_max": pytest.approx(math.radians(30.0))}


def test_the_rudder_must_reach_its_command_within_120_s():
    # reach = radians(35) / rate + 4 T_delta; T_delta = 1 s: rate = 0.6109 / 116 = 0.005266 rad/s
    limit = math.radians(35.0) / (120.0 - 4.0)
    mariner.check_params("turning-circle", {"rudder_deg": 35.0, "delta_dot_max": limit * 1.001})
    with pytest.raises(ParameterError, match="parameter 'delta_dot_max, T_delta'.*about 120 s"):
        mariner.check_params("turning-circle", {"rudder_deg": 35.0,
                                                "delta_dot_max": limit * 0.999})
    # T_delta = 25 s: 4 * 25 = 100 s of servo, 20 s left for the rate
    rate = math.radians(10.0) / 20.0
    mariner.check_params("zigzag", {"T_delta": 25.0, "delta_dot_max": rate * 1.001})
    with pytest.raises(ParameterError, match="delta_dot_max, T_delta"):
        mariner.check_params("zigzag", {"T_delta": 25.0, "delta_dot_max": rate * 0.999})


def test_zigzag_defaults_and_heading_rule():
    own, _ = mariner.check_params("zigzag")
    assert own == {"rudder_deg": 10.0, "heading_deg": 10.0, "h": 0.1}
    with pytest.raises(ParameterError, match="parameter 'heading_deg': must be > 0"):
        mariner.check_params("zigzag", {"heading_deg": 0.0})


@pytest.mark.parametrize("name, value, rule", [
    ("seed", 1.5, "must be an integer >= 0"),
    ("seed", -1.0, "must be"),
    ("reversals", 1.0, "must satisfy 2 <= \\|reversals\\| <= 20"),
    ("reversals", 2.5, "must be an integer >= 2"),
    ("sides", 3.0, "must be 1 \\(starboard first\\) or 2"),
    ("sides", 1.5, "must be an integer >= 1"),
])
def test_identify_integer_rules(name, value, rule):
    with pytest.raises(ParameterError, match=f"parameter '{name}': {rule}"):
        mariner.check_params("identify", {name: value})


def test_identify_accepts_the_edges_of_its_integer_rules():
    own, _ = mariner.check_params("identify", {"seed": 0.0, "reversals": 2.0, "sides": 2.0})
    assert (own["seed"], own["reversals"], own["sides"]) == (0.0, 2.0, 2.0)
    own, _ = mariner.check_params("identify", {"sides": 1.0, "reversals": 20.0})
    assert own["sides"] == 1.0 and own["rudder_deg"] == 10.0 and own["sample"] == 1.0


def test_unknown_and_excluded_names_are_refused_by_name():
    with pytest.raises(ParameterError, match="parameter 'Uo': unknown parameter \\(known: "
                                             "rudder_deg, h, "):
        mariner.check_params("turning-circle", {"Uo": 5.0})
    with pytest.raises(ParameterError, match="parameter 'V_c': not available here \\(V_c, "
                                             "beta_c: the manoeuvres are run in calm water\\)"):
        mariner.check_params("zigzag", {"V_c": 1.0})
    with pytest.raises(ParameterError, match="parameter 'beta_c': not available here.*Nomoto "
                                             "derivation"):
        mariner.check_params("nomoto", {"beta_c": 1.0})
    own, mp = mariner.check_params("mission", {"V_c": 0.5, "beta_c_deg": 30.0})
    assert own["V_c"] == 0.5 and own["beta_c_deg"] == 30.0 and own["Delta"] is None
    with pytest.raises(ParameterError, match="parameter 'U0': must be > 0"):
        mariner.check_params("nomoto", {"U0": -7.0})
    with pytest.raises(ParameterError, match="parameter 'U0': must satisfy 0.5 <= \\|U0\\| <= 15"):
        mariner.check_params("nomoto", {"U0": 20.0})
    with pytest.raises(ValueError, match="unknown kind 'spiral'"):
        mariner.check_params("spiral")
    with pytest.raises(ParameterError, match="parameter 'vessel': must be one of: mariner"):
        mariner.vessel("titanic")


def test_imo_limits_are_continuous_at_10_and_30_seconds():
    # 5 + L/(2U) = 10 and 17.5 + 0.75 L/U = 25 at L/U = 10; 20 and 40 at L/U = 30
    assert mariner.imo_zigzag_limits(100.0, 10.0) == pytest.approx((10.0, 25.0))
    assert mariner.imo_zigzag_limits(99.0, 10.0) == (10.0, 25.0)
    assert mariner.imo_zigzag_limits(300.0, 10.0) == pytest.approx((20.0, 40.0))
    assert mariner.imo_zigzag_limits(290.0, 10.0) == pytest.approx((19.5, 39.25))
    assert mariner.imo_zigzag_limits(101.0, 10.0) == pytest.approx((10.05, 25.075))


def test_the_ship_length_range_starts_at_20_m():
    own, mp = mariner.check_params("nomoto", {"L": 20.0})
    assert mp == {"L": 20.0}
    with pytest.raises(ParameterError, match="parameter 'L': must satisfy 20 <= \\|L\\| <= 400 m"):
        mariner.check_params("nomoto", {"L": 19.9})
    assert mariner.check_params("nomoto", {"L": 400.0})[1] == {"L": 400.0}


def test_simulate_waypoints_takes_one_step_and_refuses_zero_before_any_run(tmp_path):
    from gnc_sym.errors import OutputExistsError

    out = tmp_path / "kept.csv"
    out.write_text("keep")
    # steps = 1 passes the steps rule, so the existing file is what is refused (nothing runs)
    with pytest.raises(OutputExistsError):
        mariner.simulate_waypoints(steps=1, out=out)
    for bad in (0, 1.5, True):
        with pytest.raises(ParameterError, match="parameter 'steps': must be an integer >= 1"):
            mariner.simulate_waypoints(steps=bad, out=out)
    assert out.read_text() == "keep"


@pytest.mark.parametrize("N,E,want,worst", [
    # the approach from E = -5 m is excluded; after the first crossing the largest |y_e| is 3 m;
    # the second leg (due East, y_e = -(N - 100)) never crosses, so it adds nothing
    ([0.0, 10.0, 20.0, 30.0, 99.0, 98.0], [-5.0, 2.0, -1.0, 3.0, 10.0, 20.0],
     [-5.0, 2.0, -1.0, 3.0, 1.0, 2.0], 3.0),
    # the first leg's largest |y_e| after its first crossing is its second sample (4 m); the
    # second leg begins at sample 4 with |y_e| = 10 m and never crosses its line
    ([0.0, 10.0, 20.0, 30.0, 90.0, 95.0], [-5.0, 4.0, -1.0, 3.0, 10.0, 20.0],
     [-5.0, 4.0, -1.0, 3.0, 10.0, 5.0], 4.0),
], ids=["overshoot-after-the-first-crossing", "segments-start-at-each-switch"])
def test_leg_errors_by_hand(N, E, want, worst):
    """Legs due North then due East from (0, 0), (100, 0), (100, 100): y_e = E on the first,
    y_e = -(N - 100) on the second; the worst |y_e| counts only after a leg first crosses its
    line, each leg from the sample where it becomes active."""
    import numpy as np

    wps = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0]])
    k = np.array([1.0, 1.0, 1.0, 1.0, 2.0, 2.0])
    y_e, got = mariner._leg_errors(wps, np.array(N), np.array(E), k)
    np.testing.assert_allclose(y_e, want, atol=1e-12)
    assert got == pytest.approx(worst)


# ---------------------------------------------------------------- identification and mission
# cheap versions of the slow tests of tests/test_mariner.py (the selection of the mutation
# session): 2 reversals a trial, RK4 h = 0.5 s for the mission; independent references from
# tests/test_mariner.py (the equations typed again in numpy, the hand partials, solve_ivp)
import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

from test_mariner import (REF, _check_fit, _gauss_newton, assert_one_noise_stream,  # noqa: E402
                          hand_sway_yaw, nomoto_from, xdot_ref)

CHEAP_ID = {"sides": 2.0, "reversals": 2.0}


def _ivp_trial(first, reversals, rudder_deg=10.0, heading_deg=10.0):
    """One zig-zag trial by solve_ivp (dense): rudder first*d, reversed at +-heading, until the
    heading extremum (r = 0) after the last reversal; returns psi(t) and delta(t) and the end."""
    a, d = math.radians(heading_deg), math.radians(rudder_deg)
    x, t0, legs = np.zeros(7), 0.0, []
    sign = first
    for i in range(reversals + 1):
        if i < reversals:
            ev = lambda t, x, s=sign: s * x[5] - a  # noqa: E731
        else:
            ev = lambda t, x, s=sign: s * x[2]  # noqa: E731
        ev.terminal, ev.direction = True, 1
        sol = solve_ivp(lambda t, x, s=sign: xdot_ref(x, s * d), (t0, t0 + 2000), x,
                        method="DOP853", rtol=1e-11, atol=1e-11, max_step=0.5, events=[ev],
                        dense_output=True)
        legs.append(sol)
        x, t0 = sol.y_events[0][0], sol.t_events[0][0]
        sign = -sign

    def at(t):
        out = np.empty((len(t), 7))
        for j, tt in enumerate(t):
            leg = next((s for s in legs if tt <= s.t[-1]), legs[-1])
            out[j] = leg.sol(tt)
        return out
    return at, t0


@pytest.fixture(scope="module")
def ident_cheap():
    return mariner.identify(CHEAP_ID)


@pytest.fixture(scope="module")
def nom_hand():
    K, T1, T2, T3 = nomoto_from(*hand_sway_yaw())
    return {"K": K, "T": T1 + T2 - T3}


def test_identify_trials_are_the_zigzags_of_an_independent_integration(ident_cheap):
    """Starboard first then port first, two reversals each, ending at the heading extremum after
    the last reversal, sampled every 1 s from t = 0: heading and rudder angle at the samples."""
    trials = ident_cheap.data["trials"]
    assert [tr["first"] for tr in trials] == ["starboard", "port"]
    for tr, info, first in zip(trials, ident_cheap["trials"], (1.0, -1.0)):
        at, t_end = _ivp_trial(first, 2)
        assert info["duration"] == pytest.approx(np.floor(t_end + 1e-9), abs=1e-9)
        np.testing.assert_allclose(tr["t"], np.arange(0.0, np.floor(t_end) + 0.5, 1.0), atol=1e-12)
        X = at(tr["t"])
        np.testing.assert_allclose(tr["psi"], X[:, 5], rtol=0, atol=2e-6)
        # the rudder is rate limited: a kink inside a stored step, linearly interpolated
        np.testing.assert_allclose(tr["delta"], X[:, 6], rtol=0, atol=1e-4)
        np.testing.assert_array_equal(tr["psi_meas"], tr["psi"])   # noise_deg = 0
    assert ident_cheap["samples"] == sum(tr["t"].size - 1 for tr in trials)


def test_identify_cheap_fit_equals_an_independent_fit(ident_cheap, nom_hand):
    """(K, T, d0) minimise an independent integration's residual; std, K/T std and the
    correlation are its Gauss-Newton ones; the comparison with the derived Nomoto model uses the
    hand partials' K and T."""
    assert ident_cheap["success"]
    trials = ident_cheap.data["trials"]
    th = _check_fit(ident_cheap, trials)
    gn = _gauss_newton(trials, th)
    K, T = th[0], th[1]
    Kd, Td = nom_hand["K"], nom_hand["T"]
    assert ident_cheap["derived"] == pytest.approx({"K": Kd, "T": Td, "K_over_T": Kd / Td},
                                                   rel=1e-9)
    assert ident_cheap["rel_diff"] == pytest.approx(
        {"K": K / Kd - 1, "T": T / Td - 1, "K_over_T": (K / T) / (Kd / Td) - 1}, rel=1e-8,
        abs=1e-12)
    assert ident_cheap["K_over_T"] == pytest.approx(K / T, rel=1e-12)
    assert ident_cheap["offset_deg"] == pytest.approx(math.degrees(th[2]), rel=1e-12)
    idf = ident_cheap["identifiability"]
    assert idf["K_rel_error"] == pytest.approx(K / Kd - 1, rel=1e-8, abs=1e-12)
    assert idf["T_rel_error"] == pytest.approx(T / Td - 1, rel=1e-8, abs=1e-12)
    assert idf["rel_std_K"] == pytest.approx(gn["std"][0] / K, rel=1e-3)
    assert idf["rel_std_T"] == pytest.approx(gn["std"][1] / T, rel=1e-3)
    g = np.array([1 / T, -K / T**2, 0.0])
    assert idf["rel_std_K_over_T"] == pytest.approx(math.sqrt(g @ gn["cov"] @ g) / (K / T),
                                                    rel=1e-3)
    # the largest residual, and the RMS residual with T moved to the derived T (K/T kept)
    r_fit = np.concatenate([tr["psi_meas"][1:] - tr["psi_fit"][1:] for tr in trials])
    assert ident_cheap["residual_max_deg"] == pytest.approx(
        math.degrees(np.max(np.abs(r_fit))), rel=1e-9)
    from test_mariner import _nomoto_heading

    th_v = (K * Td / T, Td, th[2])
    rv = np.concatenate([tr["psi_meas"][1:] - _nomoto_heading(th_v, tr["t"], tr["delta"])[1:]
                         for tr in trials])
    assert idf["residual_deg_at_derived_T"] == pytest.approx(
        math.degrees(math.sqrt(np.mean(rv**2))), rel=2e-2)
    assert idf["residual_deg_at_derived_T"] > ident_cheap["residual_deg"]
    # the statement's numbers, formatted from the independent values
    st = idf["statement"]
    rel = (100 * gn["std"][0] / K, 100 * gn["std"][1] / T)
    assert f"(relative std devs {rel[0]:.2g} % and {rel[1]:.2g} % against" in st, st
    assert f"K/T is within {100 * abs((K / T) / (Kd / Td) - 1):.1f} %" in st, st
    assert (f"miss the derived K, T by {100 * (K / Kd - 1):+.1f} % and "
            f"{100 * (T / Td - 1):+.1f} %") in st, st
    assert f"moving T to the derived {Td:.1f} s" in st, st


def test_identify_condition_number_of_the_relative_K_T_information(ident_cheap):
    """cond of J^T J in relative units (K, T scaled by their values), J by central differences
    of an independent integration (solve_ivp) at the identified parameters."""
    trials = ident_cheap.data["trials"]
    from test_mariner import _nomoto_heading

    th = np.array([ident_cheap["K"], ident_cheap["T"], math.radians(ident_cheap["offset_deg"])])

    def model(tt):
        return np.concatenate([_nomoto_heading(tt, tr["t"], tr["delta"])[1:] for tr in trials])

    J = np.empty((model(th).size, 2))
    for i in range(2):
        e = np.zeros(3)
        e[i] = 1e-5 * th[i]
        J[:, i] = (model(th + e) - model(th - e)) / (2 * e[i]) * th[i]   # d/d(ln theta_i)
    ev = np.linalg.eigvalsh(J.T @ J)
    cond = ident_cheap["identifiability"]["condition_number_K_T"]
    assert cond == pytest.approx(ev.max() / ev.min(), rel=1e-3)
    st = ident_cheap["identifiability"]["statement"]
    assert f"{cond:.3g}" in st and "from one 10/10 zig-zag" in st


def test_identify_sample_too_long_for_the_trial_is_refused():
    """A 2-reversal trial lasts 138.4 s: a 15.5 s interval gives 9 samples (refused), 15 s
    gives 10 (accepted)."""
    at, t_end = _ivp_trial(1.0, 2)
    assert 9 * 15.0 < t_end < 9 * 15.5
    with pytest.raises(ParameterError, match="parameter 'sample': too long for a trial of 138 s"):
        mariner.identify({"sides": 1.0, "reversals": 2.0, "sample": 15.5})
    r = mariner.identify({"sides": 1.0, "reversals": 2.0, "sample": 15.0})
    assert r.data["trials"][0]["t"].size == 10
    assert [tr["first"] for tr in r["trials"]] == ["starboard"]


def test_identify_noise_stream_of_the_cheap_trials():
    """One default_rng(seed) stream for both trials, drawn in turn; noise_deg in degrees."""
    a = mariner.identify({**CHEAP_ID, "noise_deg": 0.3, "seed": 2.0})
    assert_one_noise_stream(a.data["trials"], 2, math.radians(0.3))


# ---------------------------------------------------------------- mission, cheap (h = 0.5 s)
def _ssa(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def _mission_ref(design, steps, h, V_c=0.0, beta_c=0.0, dmax=math.radians(35.0)):
    """The first leg of the mission, North from (0, 0) (y_e = E, chi_p = 0), by a numpy RK4 of
    the equations typed again, the PD + LOS command held over each step."""
    x = np.zeros(7)
    X, D = [x.copy()], []
    for _ in range(steps):
        psi_d = math.atan(-x[4] / design["Delta"])
        dc = min(max(-design["Kp"] * _ssa(x[5] - psi_d) - design["Kd"] * x[2], -dmax), dmax)
        f = lambda z: xdot_ref(z, dc, V_c=V_c, beta_c=beta_c)  # noqa: E731
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        X.append(x.copy())
        D.append(dc)
    return np.array(X), np.array(D)


@pytest.fixture(scope="module")
def miss_cheap():
    return mariner.mission({"h": 0.5, "V_c": 0.5, "beta_c_deg": 30.0}, steps=500)


def test_mission_design_is_problem1s_rules_on_the_hand_nomoto(miss_cheap, nom_hand):
    """K_p = T w_n^2/K, K_d = (2 zeta w_n T - 1)/K (w_n from w_b = 0.05 by the bandwidth formula),
    R_turn = U/(K delta_max), Delta = 2 (R_turn + U T), R = R_turn + U T (below half the
    shortest leg, 7.5 L)."""
    d = miss_cheap["design"]
    K, T, U = nom_hand["K"], nom_hand["T"], REF["U0"]
    zeta, wb = 1.0, 0.05
    wn = wb / math.sqrt(1 - 2 * zeta**2 + math.sqrt(4 * zeta**4 - 4 * zeta**2 + 2))
    assert d["omega_n"] == pytest.approx(wn, rel=1e-9)
    assert d["Kp"] == pytest.approx(T * wn**2 / K, rel=1e-9)
    assert d["Kd"] == pytest.approx((2 * zeta * wn * T - 1) / K, rel=1e-9)
    R = U / (K * math.radians(35.0)) + U * T
    assert R < 7.5 * REF["L"]
    assert d["R"] == pytest.approx(R, rel=1e-9) and d["Delta"] == pytest.approx(2 * R, rel=1e-9)
    assert (d["T"], d["K"]) == pytest.approx((T, K), rel=1e-9)
    np.testing.assert_allclose(miss_cheap["waypoints"],
                               np.array(mariner.MISSION_WAYPOINTS_L) * REF["L"], rtol=1e-12)
    assert miss_cheap["current"] == {"V_c": 0.5, "beta_c_deg": 30.0}
    assert miss_cheap["steps"] == 500 and miss_cheap["h"] == 0.5


def test_mission_acceptance_radius_is_capped_at_half_the_shortest_leg(nom_hand):
    """A 5 deg rudder limit: R_turn + U T exceeds 7.5 L, so R = 7.5 L; Delta stays 2 (R_turn + U T)."""
    r = mariner.mission({"h": 0.5, "delta_max_deg": 5.0}, steps=1)
    K, T, U = nom_hand["K"], nom_hand["T"], REF["U0"]
    R = U / (K * math.radians(5.0)) + U * T
    assert R > 7.5 * REF["L"]
    assert r["design"]["R"] == pytest.approx(7.5 * REF["L"], rel=1e-12)
    assert r["design"]["Delta"] == pytest.approx(2 * R, rel=1e-9)
    # given Delta and R are kept
    r = mariner.mission({"h": 0.5, "Delta": 500.0, "R": 300.0}, steps=1)
    assert (r["design"]["Delta"], r["design"]["R"]) == (500.0, 300.0)


def test_mission_first_leg_in_a_current_equals_an_independent_rk4(miss_cheap):
    """500 steps of 0.5 s (before the first switch, near 290 s) in a 0.5 m/s current towards 30 deg: the
    nonlinear run's states and rudder commands against a numpy RK4 of the loop typed again."""
    res = miss_cheap.data["derived"]["res"]
    X, D = _mission_ref(miss_cheap["design"], 500, 0.5, V_c=0.5, beta_c=math.radians(30.0))
    np.testing.assert_allclose(res.t, 0.5 * np.arange(501), atol=1e-12)
    for i, n in enumerate(mariner.STATE_NAMES):
        np.testing.assert_allclose(res[n], X[:, i], rtol=1e-7, atol=1e-9 * max(1.0, np.abs(X[:, i]).max()),
                                   err_msg=n)
    np.testing.assert_array_equal(res["waypoint"], np.ones(501))
    np.testing.assert_allclose(res.outputs["delta_c"], D, rtol=1e-7, atol=1e-12)
    assert np.abs(X[:, 4]).max() > 5.0     # the current sets the ship off: the law acts


def test_mission_summary_by_the_definitions(miss_cheap):
    """Not finished in 250 s: the summary over the whole run, y_e = E on the first leg; the
    rudder statistics over the commands of the steps."""
    res = miss_cheap.data["derived"]["res"]
    s = miss_cheap["nonlinear"]
    y = res["E"]                          # first leg North from (0, 0): y_e = E
    assert s["waypoints_reached"] == 0 and not s["finished"] and s["waypoints_total"] == 4
    assert s["time"] == pytest.approx(250.0)
    assert s["rms_cross_track"] == pytest.approx(math.sqrt(np.mean(y**2)), rel=1e-9)
    assert s["max_cross_track"] == pytest.approx(np.max(np.abs(y)), rel=1e-9)
    dc = res.outputs["delta_c"]
    assert s["max_abs_rudder_deg"] == pytest.approx(math.degrees(np.max(np.abs(dc))), rel=1e-9)
    assert s["mean_abs_rudder_deg"] == pytest.approx(math.degrees(np.mean(np.abs(dc))), rel=1e-9)
    # the largest |y_e| after the first crossing of the line (E changes sign)
    cross = np.nonzero(np.sign(y[1:]) != np.sign(y[:-1]))[0]
    want = np.max(np.abs(y[cross[0] + 1:])) if cross.size else 0.0
    assert s["max_overshoot"] == pytest.approx(want, rel=1e-9, abs=1e-12)
    assert miss_cheap["params"]["beta_c"] == pytest.approx(math.radians(30.0))


def test_mission_linear_prediction_summary(miss_cheap):
    """The linear run (Nomoto ship at U0, no current): its summary by the definitions, over the
    samples up to the end of the run."""
    lin, s = miss_cheap.data["linear"], miss_cheap["linear"]
    wps = np.array(mariner.MISSION_WAYPOINTS_L) * REF["L"]
    N, E = np.asarray(lin["N"]), np.asarray(lin["E"])
    end = lin["end"]
    assert s["finished"] and s["waypoints_reached"] == 4
    assert s["time"] == pytest.approx(lin["t"][end])
    k = np.asarray(miss_cheap.data["linear"]["t"]).size
    assert k > end
    # y_e to the active leg, by hand: the cross product of the leg direction and the position
    ye = np.asarray(lin["y_e"])
    assert ye.size == end + 1
    assert s["rms_cross_track"] == pytest.approx(math.sqrt(np.mean(ye**2)), rel=1e-12)
    assert s["max_cross_track"] == pytest.approx(np.max(np.abs(ye)), rel=1e-12)
    # on the first leg (North from the origin) y_e = E
    first = np.hypot(N - wps[1, 0], E - wps[1, 1]) > 1.01 * miss_cheap["design"]["R"]
    first &= np.arange(N.size) < np.argmax(~first)
    np.testing.assert_allclose(ye[first[:end + 1]], E[:end + 1][first[:end + 1]], atol=1e-9)


def test_mission_steps_rule_and_default():
    """steps must be an integer >= 1; by default three times the sailing time of the 65 L path."""
    for bad in (0, 2.5, True):
        with pytest.raises(ParameterError, match="parameter 'steps': must be an integer >= 1"):
            mariner.mission({"h": 0.5}, steps=bad)
    r = mariner.mission({"h": 0.5}, steps=None)      # the step compiled for the tests above
    assert r["steps"] == math.ceil(3.0 * 65 * REF["L"] / REF["U0"] / 0.5) + 1 == 8134
    assert r["nonlinear"]["finished"] and r["nonlinear"]["waypoints_reached"] == 4


def test_simulate_waypoints_csv_and_summary(tmp_path):
    """The scenario's CSV holds t and the eight states of the nonlinear run (checked against the
    numpy RK4), the final waypoint as an integer; an existing file is kept unless force."""
    out = tmp_path / "track.csv"
    s = mariner.simulate_waypoints(steps=4, out=out, params={"h": 0.5})
    assert s["steps"] == 4 and s["dt"] == 0.5 and s["files"] == [str(out)]
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    X, _ = _mission_ref(s["design"], 4, 0.5)
    np.testing.assert_allclose(rows[:, 0], 0.5 * np.arange(5), atol=1e-12)
    np.testing.assert_allclose(rows[:, 1:8], X, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(rows[:, 8], 1.0)
    assert s["final_state"]["waypoint"] == 1 and isinstance(s["final_state"]["waypoint"], int)
    assert s["final_state"]["N"] == pytest.approx(X[-1, 3], rel=1e-9)
    assert "identified" not in s and s["backend"] == s["nonlinear"]["backend"]
    assert s["linear"]["finished"]
    s2 = mariner.simulate_waypoints(steps=2, out=out, params={"h": 0.5}, force=True)
    assert np.loadtxt(out, delimiter=",", skiprows=1).shape == (3, 9) and s2["steps"] == 2
    sc = mariner.SCENARIOS["mariner-waypoints"]
    assert sc.simulate is mariner.simulate_waypoints and sc.params is mariner.MISSION_PARAMS


def test_vessel_mariner_and_unstable_sway_yaw_refused():
    m = mariner.vessel("mariner")
    assert m.state_names == ["u", "v", "r", "N", "E", "psi", "delta"]
    # Yv > 0 (a sway force that pushes along the sway): an unstable pole, no Nomoto form
    with pytest.raises(mariner.GncError, match="not real and stable"):
        mariner.nomoto({"Yv": 1160e-5})


# ---------------------------------------------------------------- the symbolic Nomoto model, fit refusals
def test_nomoto_symbolic_time_constants_and_gain_at_the_defaults():
    """The SymPy T1, T2 (larger and smaller root), T3, K, T1 T2 and T1 + T2 evaluated at the
    default parameters equal those of the hand partials through scipy's ss2tf."""
    import sympy

    s = mariner.nomoto_symbolic()
    S = s["symbols"]
    vals = {S[k]: v for k, v in REF.items() if k in S}
    vals.update({S[k]: v for k, v in (("delta_max", math.radians(40.0)), ("T_delta", 1.0),
                                       ("delta_dot_max", math.radians(5.0)), ("V_c", 0.0),
                                       ("beta_c", 0.0)) if k in S})
    K, T1, T2, T3 = nomoto_from(*hand_sway_yaw())
    for key, want in (("T1", T1), ("T2", T2), ("T3", T3), ("K", K), ("T1T2", T1 * T2),
                      ("T1_plus_T2", T1 + T2)):
        got = float(sympy.N(s[key].subs(vals)))
        assert got == pytest.approx(want, rel=1e-9), key


def test_complex_sway_yaw_poles_are_refused():
    """N'_v = +264e-5 (the sign flipped): the sway-yaw poles are -0.0678 +- 0.0351j (hand
    partials), stable but oscillatory: no second-order Nomoto form with real time constants."""
    c = dict(REF, Nv=264e-5)
    ev = np.linalg.eigvals(hand_sway_yaw(c)[0])
    assert np.all(ev.real < 0) and np.all(np.abs(ev.imag) > 0.03)
    with pytest.raises(mariner.GncError, match="not real and stable"):
        mariner.nomoto({"Nv": 264e-5})


@pytest.mark.parametrize("bad", ["short", "shape", "interval"])
def test_fit_nomoto_refuses_records_it_cannot_fit(bad):
    t = np.arange(0.0, 20.0, 1.0)
    psi, delta = 0.01 * t, np.full(t.size, 0.1)
    rec = {"short": (t[:4], psi[:4], delta[:4]), "shape": (t, psi[:-1], delta),
           "interval": (np.r_[t[:10], t[10:] + 0.5], psi, delta)}[bad]
    with pytest.raises(mariner.GncError, match="at least 5 samples of \\(t, psi, delta\\) at the "
                                               "same uniform interval"):
        mariner.fit_nomoto([(t, psi, delta), rec])


def test_zigzag_imo_criteria_by_the_pair_of_angles():
    """20/20: only the first overshoot, limit 25 deg, applies; any other pair: a note, no
    criterion (IMO MSC.137(76) sets limits for 10/10 and 20/20 only)."""
    r = mariner.zigzag({"rudder_deg": 20.0, "heading_deg": 20.0})
    c = r["imo"]["first_overshoot"]
    assert c["limit"] == 25.0 and c["applies"] is True and c["unit"] == "deg"
    assert c["margin"] == pytest.approx(25.0 - r["first_overshoot_deg"], rel=1e-12)
    assert "second_overshoot" not in r["imo"] and "initial_turning" not in r["imo"]
    r = mariner.zigzag({"rudder_deg": 15.0, "heading_deg": 10.0})
    assert set(r["imo"]) == {"L", "U", "L_over_U", "note"}
    assert r["imo"]["L_over_U"] == pytest.approx(REF["L"] / REF["U0"], rel=1e-12)


def test_identify_refusal_names_the_trial_duration_rounded():
    """With 10.5986 deg of rudder the 2-reversal trial ends at 134.5012 s (solve_ivp; the RK4
    run's last stored sample before it is 3 ms earlier): the refusal of a 60 s interval names
    135 s, the end of the record rounded."""
    _at, t_end = _ivp_trial(1.0, 2, rudder_deg=10.5986)
    assert 134.5005 < t_end < 134.502
    with pytest.raises(ParameterError, match="too long for a trial of 135 s"):
        mariner.identify({"sides": 1.0, "reversals": 2.0, "rudder_deg": 10.5986, "sample": 60.0})
