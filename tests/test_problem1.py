"""Problem 1 (ship path following) against values worked out independently.

The expected values are typed from the hand derivation (closed forms in the exam's ERRATA) or
computed here with scipy from hand-typed matrices, never taken from the code under test.
"""
import json
import math

import numpy as np
import pytest
import scipy.linalg as sla
import sympy as sp

from gnc_sym.cli import main
from gnc_sym.derivations import problem1 as p1
from gnc_sym.derivations import problem1_report as p1r
from gnc_sym.errors import DesignError, ParameterError
from gnc_sym.io import to_jsonable

S2 = math.sqrt(2.0)
OTHER = {"T": 40.0, "K": 0.05, "U": 6.0, "delta_deg": -15.0, "zeta": 0.8, "omega_b": 0.2,
         "Kp_los": 0.02, "y_e_max": 20.0, "delta_max_deg": 30.0, "z_max": 800.0}


@pytest.fixture(scope="module")
def exam():
    return p1.solve()


@pytest.fixture(scope="module")
def other():
    return p1.solve(OTHER)


def hand_mission_geometry(U, K, T, delta_max_deg, L_min=2000.0):
    """1h's (R, Δ) by hand (ERRATA 11): R_turn + U T, capped at half the shortest leg, and twice it."""
    base = U / (abs(K) * math.radians(delta_max_deg)) + U * T
    return min(base, L_min / 2), 2 * base


def hand_wn(zeta, omega_b):
    """ω_n from ω_b = ω_n √(1 − 2ζ² + √(4ζ⁴ − 4ζ² + 2)) (hand derivation, [F21] §15.3)."""
    return omega_b / math.sqrt(1 - 2 * zeta**2 + math.sqrt(4 * zeta**4 - 4 * zeta**2 + 2))


# ------------------------------------------------------------------------------------------ keys
def test_contract_keys_and_json(exam):
    want = {"1a": ["turning_rate", "turning_radius"],
            "1b": ["assumptions", "psi_dot", "y_e_dot"],
            "1c": ["states", "A", "b", "c", "Q", "R", "K", "P", "poles"],
            "1d": ["states", "A", "b", "c", "Q", "R", "K", "P", "poles"],
            "1e": ["f", "equilibrium", "linearised", "exponentially_stable_if"],
            "1f": ["omega_n", "Kp", "Kd", "bandwidth"],
            "1h": ["acceptance_radius", "lookahead", "waypoints_reached", "max_cross_track"]}
    for key, fields in want.items():
        for f in fields:
            assert f in exam[key], (key, f)
    j = json.loads(json.dumps(to_jsonable(exam)))
    assert j["1c"]["states"] == ["y_e", "psi", "r"]
    assert j["1d"]["states"] == ["z", "y_e", "psi", "r"]
    assert isinstance(j["1c"]["R"], float) and isinstance(j["1d"]["R"], float)
    assert len(j["1c"]["K"]) == 3 and len(j["1d"]["K"]) == 4
    assert all(len(z) == 2 for z in j["1c"]["poles"])  # [re, im]
    for key, f in [("1b", "psi_dot"), ("1b", "y_e_dot"), ("1e", "f"), ("1e", "linearised"),
                   ("1e", "exponentially_stable_if")]:
        sp.sympify(j[key][f])
    for f in ("omega_n", "Kp", "Kd"):
        sp.sympify(j["1f"]["exact"][f])
        sp.sympify(j["1f"]["formulas"][f])
    for name in ("T", "K", "U", "delta_deg", "zeta", "omega_b", "Kp_los", "Delta", "R"):
        assert isinstance(j["params"][name], float)


# ------------------------------------------------------------------------------------------ 1a
def test_1a_exam_radius_is_1800_over_pi(exam):
    assert exam["1a"]["turning_radius"] == pytest.approx(1800 / math.pi, rel=1e-10)
    assert exam["1a"]["turning_rate"] == pytest.approx(0.1 * math.radians(10), rel=1e-10)
    assert sp.simplify(sp.sympify(exam["1a"]["turning_radius_exact"]) - 1800 / sp.pi) == 0


def test_1a_general_closed_form(other):
    d = math.radians(OTHER["delta_deg"])
    assert other["1a"]["turning_rate"] == pytest.approx(OTHER["K"] * d, rel=1e-10)
    assert other["1a"]["turning_radius"] == pytest.approx(OTHER["U"] / abs(OTHER["K"] * d),
                                                          rel=1e-10)
    U, K, delta = sp.symbols("U K delta")
    # a radius is a length: R = U/|K δ| (K or δ may be negative)
    assert sp.simplify(other["1a"]["turning_radius_formula"] - U / sp.Abs(K * delta)) == 0


# ------------------------------------------------------------------------------------------ 1b
def test_1b_reduced_equations(exam):
    U, psi, r = sp.symbols("U psi r")
    assert sp.sympify(str(exam["1b"]["psi_dot"])) == r
    assert sp.sympify(str(exam["1b"]["y_e_dot"])) == U * psi
    text = " | ".join(exam["1b"]["assumptions"])
    for a in ("v = 0", "w = 0", "q = 0", "u = U", "phi small", "theta small", "psi small"):
        assert a in text, a


# ------------------------------------------------------------------------------------------ 1c
def _hand_abc(T, K, U):
    A = np.array([[0, U, 0], [0, 0, 1], [0, 0, -1 / T]], float)
    b = np.array([0, 0, K / T], float)
    return A, b, np.array([1.0, 0, 0])


@pytest.mark.parametrize("which", ["exam", "other"])
def test_1c_matrices_and_lqr_vs_scipy(which, exam, other):
    res, P = (exam, {**{k: v[0] for k, v in p1.PARAMS.items()}}) if which == "exam" else \
        (other, {**{k: v[0] for k, v in p1.PARAMS.items()}, **OTHER})
    c1 = res["1c"]
    A, b, c = _hand_abc(P["T"], P["K"], P["U"])
    np.testing.assert_allclose(c1["A"], A, atol=1e-14)
    np.testing.assert_allclose(c1["b"], b, atol=1e-14)
    np.testing.assert_allclose(c1["c"], c, atol=1e-14)
    q, R = 1 / P["y_e_max"]**2, 1 / math.radians(P["delta_max_deg"])**2   # Bryson
    Q = np.diag([q, 0, 0])
    np.testing.assert_allclose(c1["Q"], Q, atol=1e-15)
    assert c1["R"] == pytest.approx(R, rel=1e-12)
    Pare = sla.solve_continuous_are(A, b[:, None], Q, np.array([[R]]))
    K = (b @ Pare) / R
    np.testing.assert_allclose(c1["P"], Pare, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(c1["K"], K, rtol=1e-7)
    np.testing.assert_allclose(np.sort_complex(c1["poles"]),
                               np.sort_complex(np.linalg.eigvals(A - np.outer(b, K))), rtol=1e-6)
    assert np.all(np.real(c1["poles"]) < 0)


# ------------------------------------------------------------------------------------------ 1d
def test_1d_augmented_lqr_vs_scipy(exam):
    P = {k: v[0] for k, v in p1.PARAMS.items()}
    A, b, c = _hand_abc(P["T"], P["K"], P["U"])
    Aa = np.zeros((4, 4))
    Aa[0, 1:] = c
    Aa[1:, 1:] = A
    ba = np.array([0, 0, 0, P["K"] / P["T"]])  # 4x1 (ERRATA 4)
    d = exam["1d"]
    np.testing.assert_allclose(d["A"], Aa, atol=1e-14)
    np.testing.assert_allclose(np.ravel(d["b"]), ba, atol=1e-14)
    assert np.asarray(d["b"]).size == 4
    np.testing.assert_allclose(d["c"], [0, 1, 0, 0], atol=0)
    Q = np.diag([1 / P["z_max"]**2, 1 / P["y_e_max"]**2, 0, 0])
    R = 1 / math.radians(P["delta_max_deg"])**2
    np.testing.assert_allclose(d["Q"], Q, atol=1e-16)
    Pare = sla.solve_continuous_are(Aa, ba[:, None], Q, np.array([[R]]))
    np.testing.assert_allclose(d["K"], (ba @ Pare) / R, rtol=1e-6)
    assert np.all(np.real(d["poles"]) < 0)


def test_1d_weighting_only_c_a_is_refused(exam):
    d = exam["1d"]
    assert d["c_a_only_refused"] and "detectable" in d["c_a_only_refused"]
    assert d["pbh_rank_at_0_c_a_only"] == 3
    # independent PBH check of the same claim: rank [0*I - A_a; c_a^T] = 3 < 4
    Aa = np.asarray(d["A"])
    assert np.linalg.matrix_rank(np.vstack([-Aa, [[0, 1, 0, 0]]])) == 3


# ------------------------------------------------------------------------------------------ 1e
def test_1e_expressions_match_hand_derivation(exam):
    U, Kp, y = sp.symbols("U Kp y_e")
    e = exam["1e"]
    f_hand = -U * Kp * y / sp.sqrt(1 + Kp**2 * y**2)
    assert sp.simplify(sp.sympify(str(e["f"])) - f_hand) == 0
    assert e["equilibrium"] == 0.0
    assert sp.expand(sp.sympify(str(e["linearised"])) - (-U * Kp * y)) == 0
    cond = sp.sympify(e["exponentially_stable_if"])
    for u, k, want in [(10, 0.01, True), (10, -0.01, False), (-1, -1, True), (1, 0, False)]:
        assert bool(cond.subs({U: u, Kp: k})) is want
    assert sp.sympify(str(e["f_limit"])) == -U  # |ẏ_e| < U: not GES (ERRATA 6)


# ------------------------------------------------------------------------------------------ 1f
def test_1f_exact_closed_forms_for_the_exam(exam):
    f = exam["1f"]
    wn = 0.3 / math.sqrt(S2 - 1)
    Kp = 19.8 * (1 + S2)
    Kd = 132 / math.sqrt(S2 - 1) - 10
    assert f["omega_n"] == pytest.approx(wn, rel=1e-12)
    assert f["Kp"] == pytest.approx(Kp, rel=1e-12)
    assert f["Kd"] == pytest.approx(Kd, rel=1e-12)
    r2 = sp.sqrt(2)
    typed = {"omega_n": sp.Rational(3, 10) / sp.sqrt(r2 - 1),
             "Kp": sp.Rational(198, 10) * (1 + r2),
             "Kd": 132 / sp.sqrt(r2 - 1) - 10}
    for k, v in typed.items():
        assert sp.simplify(sp.sympify(f["exact"][k]) - v) == 0, k
    assert f["bandwidth"] == pytest.approx(0.3, abs=1e-6)
    # printed values beside the exact ones (ERRATA 9). Independent of the module's constants: the
    # printed gains are the exact formulas at the printed, rounded ω_n = 0.47 (T = 22, K = 0.1,
    # ζ = 1), rounded to one decimal by hand: Kp = 22·0.47²/0.1 = 48.598, Kd = (2·0.47·22 − 1)/0.1
    # = 196.8
    pr = f["printed"]
    assert pr["Kp"] == pytest.approx(22 * 0.47 ** 2 / 0.1, abs=0.05)
    assert pr["Kd"] == pytest.approx((2 * 0.47 * 22 - 1) / 0.1, abs=0.05)
    assert pr["omega_n"] == pytest.approx(0.47, abs=5e-3)
    # the bandwidth of the loop with the printed gains, from the closed form of a second-order
    # system: ω_n² = K Kp/T, 2ζω_n = (1 + K Kd)/T, ω_b = ω_n √(1 − 2ζ² + √(4ζ⁴ − 4ζ² + 2))
    wn_p = math.sqrt(0.1 * pr["Kp"] / 22)
    z_p = (1 + 0.1 * pr["Kd"]) / 22 / (2 * wn_p)
    wb_p = wn_p * math.sqrt(1 - 2 * z_p**2 + math.sqrt(4 * z_p**4 - 4 * z_p**2 + 2))
    assert pr["bandwidth"] == pytest.approx(wb_p, rel=1e-9)
    assert pr["Kp_rel_error"] == pytest.approx(pr["Kp"] / Kp - 1, rel=1e-12)
    assert pr["Kd_rel_error"] == pytest.approx(pr["Kd"] / Kd - 1, rel=1e-12)
    assert "zeta" in f["printed_zeta_refused"]


@pytest.mark.parametrize("T,K,zeta,omega_b", [(40.0, 0.05, 0.8, 0.2), (10.0, 0.3, 0.7, 0.5),
                                              (22.0, -0.1, 1.0, 0.3)])
def test_1f_general_parameters(T, K, zeta, omega_b):
    f = p1.pd_design(T, K, zeta, omega_b)
    wn = hand_wn(zeta, omega_b)
    assert f["omega_n"] == pytest.approx(wn, rel=1e-12)
    assert f["Kp"] == pytest.approx(T * wn**2 / K, rel=1e-12)
    assert f["Kd"] == pytest.approx((2 * zeta * wn * T - 1) / K, rel=1e-12)
    assert f["bandwidth"] == pytest.approx(omega_b, abs=1e-6)
    # independent check: |H(j ω_b)| = 1/√2 for H = (K Kp/T)/(s² + (1+K Kd)/T s + K Kp/T)
    s = 1j * omega_b
    H = (K * f["Kp"] / T) / (s**2 + (1 + K * f["Kd"]) / T * s + K * f["Kp"] / T)
    assert abs(H) == pytest.approx(1 / S2, rel=1e-9)


def test_1f_other_parameters_through_solve(other):
    wn = hand_wn(OTHER["zeta"], OTHER["omega_b"])
    assert other["1f"]["Kp"] == pytest.approx(OTHER["T"] * wn**2 / OTHER["K"], rel=1e-12)
    assert other["1f"]["bandwidth"] == pytest.approx(OTHER["omega_b"], abs=1e-6)
    assert "printed" not in other["1f"]


def test_1f_negative_gain_refused():
    with pytest.raises(DesignError, match="zeta"):
        p1.solve({"zeta": 0.1})
    with pytest.raises(DesignError, match="zeta"):
        p1.pd_design(22.0, 0.1, 0.1, 0.3)


# ------------------------------------------------------------------------------------------ 1g
def test_1g_blocks_and_composition(exam):
    sig = {tuple(s) for s in exam["1g"]["signals"]}
    for edge in [("los_guidance", "pd_autopilot", "psi_d"), ("pd_autopilot", "nomoto_ship", "delta"),
                 ("nomoto_ship", "pd_autopilot", "psi"), ("nomoto_ship", "pd_autopilot", "r"),
                 ("nomoto_ship", "cross_track", "psi"), ("cross_track", "los_guidance", "y_e")]:
        assert edge in sig, edge
    lb = p1.loop_blocks()
    loop = lb["loop"]
    assert loop.state_names == ["y_e", "psi", "r"] and loop.input_names == []
    rng = np.random.default_rng(1)
    for _ in range(5):
        y, psi, r = rng.normal(size=3) * [50, 0.3, 0.02]
        kl, kp, kd, T, K, U, chi = 0.01, 47.8, 195.1, 22.0, 0.1, 10.0, 0.2
        delta = -kp * (psi - math.atan(-kl * y)) - kd * r
        want = [U * math.sin(psi - chi), r, (K * delta - r) / T]
        got = loop.xdot({"y_e": y, "psi": psi, "r": r},
                        params={"Kp_los": kl, "Kp": kp, "Kd": kd, "T": T, "K": K, "U": U,
                                "chi_p": chi})
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)


# ------------------------------------------------------------------------------------------ 1h
def test_1h_mission_reaches_every_waypoint(exam):
    h = exam["1h"]
    assert h["waypoints_reached"] == h["waypoints_total"] == 3
    assert h["finished"]
    assert h["lookahead"] > 0 and 0 < h["acceptance_radius"] < 2000
    # after a switch inside the circle the ship is at most about R off the new leg
    assert 0 < h["max_cross_track"] <= 1.05 * h["acceptance_radius"]
    # ERRATA 11 geometry by hand: R = min(U/(|K| δ_max) + U T, L_min/2), Δ = 2 (U/(|K| δ_max) + U T)
    R, Delta = hand_mission_geometry(10.0, 0.1, 22.0, 35.0)
    assert (R, Delta) == pytest.approx((383.702, 767.404), abs=1e-3)
    assert h["acceptance_radius"] == pytest.approx(R, rel=1e-12)
    assert h["lookahead"] == pytest.approx(Delta, rel=1e-12)
    assert exam["params"]["Delta"] == pytest.approx(Delta, rel=1e-12)
    assert exam["params"]["R"] == pytest.approx(R, rel=1e-12)


def test_1h_geometry_of_another_ship(other):
    R, Delta = hand_mission_geometry(OTHER["U"], OTHER["K"], OTHER["T"], OTHER["delta_max_deg"])
    assert R < 1000.0  # not capped: the circle is U/(|K| δ_max) + U T
    assert other["1h"]["acceptance_radius"] == pytest.approx(R, rel=1e-12)
    assert other["1h"]["lookahead"] == pytest.approx(Delta, rel=1e-12)
    assert other["params"]["R"] == pytest.approx(R, rel=1e-12)
    assert other["params"]["Delta"] == pytest.approx(Delta, rel=1e-12)


def test_1h_slow_turning_ship_still_switches():
    """ERRATA 11: Δ and R from the turning ability also work for a slow-turning ship."""
    res = p1.solve({"T": 60.0, "K": 0.03})
    assert res["1h"]["waypoints_reached"] == 3
    R_turn = 10.0 / (0.03 * math.radians(35))
    assert res["1h"]["turning_radius"] == pytest.approx(R_turn, rel=1e-12)
    assert res["1h"]["acceptance_radius"] > R_turn
    # here R_turn + U T > L_min/2: the circle is capped at 1000 m, the lookahead is not
    R, Delta = hand_mission_geometry(10.0, 0.03, 60.0, 35.0)
    assert R == 1000.0
    assert res["1h"]["acceptance_radius"] == pytest.approx(R, rel=1e-12)
    assert res["1h"]["lookahead"] == pytest.approx(Delta, rel=1e-12)


def test_1h_given_geometry_is_used():
    res = p1.solve({"Delta": 800.0, "R": 400.0})
    assert res["1h"]["lookahead"] == 800.0 and res["1h"]["acceptance_radius"] == 400.0


# ------------------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("params,name", [
    ({"X": 1.0}, "X"), ({"T": "abc"}, "T"), ({"T": 0.0}, "T"), ({"T": -1.0}, "T"),
    ({"K": 0.0}, "K"), ({"U": 0.0}, "U"), ({"U": -3.0}, "U"), ({"zeta": 0.0}, "zeta"),
    ({"omega_b": -0.3}, "omega_b"), ({"Delta": 0.0}, "Delta"), ({"Delta": -5.0}, "Delta"),
    ({"R": 2500.0}, "R"), ({"delta_deg": float("nan")}, "delta_deg"),
])
def test_bad_input_is_a_parameter_error(params, name):
    with pytest.raises(ParameterError) as err:
        p1.solve(params)
    msg = str(err.value)
    assert f"'{name}'" in msg and "\n" not in msg


def test_cli_reports_bad_input_as_one_line(capsys):
    assert main(["solve", "--problem", "1", "--set", "T=-1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'T'" in err and "> 0" in err
    assert main(["solve", "--problem", "1", "--set", "R=5000"]) == 2
    err = capsys.readouterr().err.strip()
    assert "'R'" in err and "leg" in err


def test_cli_json_with_set(capsys):
    assert main(["solve", "--problem", "1", "--json", "--set", "U=5", "--set", "delta_deg=20"]) == 0
    j = json.loads(capsys.readouterr().out)
    assert j["1a"]["turning_radius"] == pytest.approx(5 / (0.1 * math.radians(20)), rel=1e-10)
    assert j["params"]["U"] == 5.0


# ------------------------------------------------------------------------------------------ text, report
@pytest.fixture(scope="module")
def report_run(exam, tmp_path_factory):
    """``p1r.report`` run once for the three report tests, as each ran it before: with
    ``p1.waypoint_mission`` refused (1h is drawn from the Result's data, the mission is not
    simulated again) and every figure saved recorded. Returns (markdown, saved, folder)."""
    from report_figures import report_once

    folder = tmp_path_factory.mktemp("p1_report")
    md, saved = report_once(p1r, exam, folder, refuse=[(p1, "waypoint_mission")],
                            message="report() simulated the mission again")
    return md, saved, folder


def test_text_and_report(exam, report_run):
    t = p1r.text(exam)
    for k in ("1a", "1b", "1c", "1d", "1e", "1f", "1g", "1h"):
        assert k in t
    md, _, folder = report_run
    import re

    figs = re.findall(r"\(figures/([\w.-]+\.png)\)", md)
    assert {"p1_block_diagram.png", "p1_mission.png", "p1_lqr_response.png"} <= set(figs)
    for name in figs:
        assert (folder / name).stat().st_size > 1000
    cited = {int(n) for n in re.findall(r"ERRATA (\d+)", md)}
    cited |= {int(n) for n in re.findall(r"\| (\d+)(?:, (\d+))? \|$", md, flags=re.M)
              for n in n if n}
    assert set(range(1, 12)) <= cited
    assert "48.6" in md and "47.80" in md  # printed beside exact


# ------------------------------------------------------------------------------------------ Result
def test_1h_reports_whole_run_and_path_keeping_separately(exam):
    h = exam["1h"]
    m = exam.data["mission"]
    y, k = np.asarray(m["y_e"]), np.asarray(m["waypoint"])
    # whole run, corners included: the jump to the new leg after a switch is in it
    assert h["max_cross_track"] == pytest.approx(np.abs(y).max(), rel=1e-12)
    assert h["max_cross_track"] > 0.5 * h["acceptance_radius"]
    # path keeping after a leg is crossed, recomputed here leg by leg
    worst = 0.0
    for leg in np.unique(k):
        yl = y[k == leg]
        sides = np.sign(yl)
        crossed = np.nonzero(sides[1:] != sides[:-1])[0]
        if crossed.size:
            worst = max(worst, np.abs(yl[crossed[0] + 1:]).max())
    assert h["max_overshoot"] == pytest.approx(worst, abs=1e-9)
    assert h["max_overshoot"] <= h["max_cross_track"]
    assert len(h["cross_track_before_switch"]) == h["waypoints_reached"]


def test_report_draws_1h_from_result_data(exam, report_run):
    md, _, folder = report_run          # made with waypoint_mission refused
    assert (folder / "p1_mission.png").stat().st_size > 1000
    assert "corners included" in md and "once the first leg is acquired" not in md
    assert "data" not in to_jsonable(exam) and "mission" not in json.dumps(to_jsonable(exam))


def test_printed_zeta_is_refused_without_changing_the_design():
    with pytest.raises(DesignError, match="zeta"):
        p1.pd_design(22.0, 0.1, 0.1, 0.3)
    f = p1.pd_design(22.0, 0.1, 1.0, 0.3)
    assert f["Kp"] == pytest.approx(19.8 * (1 + S2), rel=1e-12)


def test_old_spelling_R_accept_still_sets_R():
    """One name for one thing: the acceptance radius is R (as in ship-waypoints); the old --set
    spelling R_accept sets the same parameter."""
    new = p1.solve({"Delta": 800.0, "R": 400.0})
    old = p1.solve({"Delta": 800.0, "R_accept": 400.0})
    assert old["params"]["R"] == new["params"]["R"] == 400.0
    assert old["1h"]["acceptance_radius"] == new["1h"]["acceptance_radius"] == 400.0
    assert old["1h"]["max_cross_track"] == new["1h"]["max_cross_track"]


def test_report_figures_explain_themselves(exam, report_run):
    from report_figures import check_report_figures

    md, saved, _ = report_run
    check_report_figures(p1r, exam, None, None, diagrams=("p1_block_diagram.png",),
                         ran=(md, saved))
    assert {n for _, n in saved} >= {"p1_lqr_response.png", "p1_mission.png"}
