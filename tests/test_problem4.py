"""Problem 4: the answers, and the evidence against closed forms typed here by hand.

Sources of the hand formulas: Fossen 2021 Ch. 4 (natural periods, hydrostatics as in MSS otter.m),
Ch. 3 (H(r) system transformation), Ch. 6 (linear manoeuvring model with the Munk moment),
Ch. 15 (PD/PID pole placement); actuator-disc momentum theory for the slipstream.
"""
import json
import math

import numpy as np
import pytest

from gnc_sym.derivations import problem4
from gnc_sym.derivations import problem4_report
from gnc_sym.errors import DesignError, ParameterError
from gnc_sym.io import Result, to_jsonable
from gnc_sym.models import ship_hydro as hydro

RHO, G = 1025.0, 9.81


@pytest.fixture(scope="module")
def res():
    return problem4.solve()


def test_answers(res):
    assert {k: res[k]["answer"] for k in ("4a", "4b", "4c", "4d", "4e")} == {
        "4a": "YES", "4b": "YES", "4c": "NO", "4d": "NO", "4e": "YES"}
    assert set(res["params"]) == set(problem4.PARAMS)
    json.dumps(to_jsonable(res))  # the CLI's --json must be able to print it


def _otter_by_hand(mp, rp=(0.05, 0.0, -0.35)):
    """Otter hydrostatics typed from MSS otter.m (keel at the light draught, I about the CG)."""
    m, L, Bp, yp, Cw, Cb = 55.0, 2.0, 0.25, 0.395, 0.75, 0.4
    nabla = (m + mp) / RHO
    T = nabla / (2 * Cb * Bp * L)
    T0 = (m / RHO) / (2 * Cb * Bp * L)
    Aw = Cw * L * Bp
    IT = 2 / 12 * L * Bp**3 * 6 * Cw**3 / ((1 + Cw) * (1 + 2 * Cw)) + 2 * Aw * yp**2
    IL = 0.8 * 2 / 12 * Bp * L**3
    KB = (5 * T / 2 - nabla / (2 * L * Bp)) / 3
    zg = (m * -0.2 + mp * rp[2]) / (m + mp)
    xg = (m * 0.2 + mp * rp[0]) / (m + mp)
    GMT, GML = KB + IT / nabla - (T0 - zg), KB + IL / nabla - (T0 - zg)
    Ix = m * (0.4 * 1.08) ** 2 + m * (-0.2 - zg) ** 2 + mp * (rp[2] - zg) ** 2
    Iy = m * 0.5**2 + m * ((0.2 - xg) ** 2 + (-0.2 - zg) ** 2) + mp * ((rp[0] - xg) ** 2
                                                                      + (rp[2] - zg) ** 2)
    Troll = 2 * np.pi * np.sqrt(1.2 * Ix / (RHO * G * nabla * GMT))
    Tpitch = 2 * np.pi * np.sqrt(1.8 * Iy / (RHO * G * nabla * GML))
    return {"draft": T, "GM_T": GMT, "GM_L": GML, "T_roll": Troll, "T_pitch": Tpitch}


def test_4a_periods_against_formula(res):
    ev = res["4a"]["evidence"]
    for name, mp in (("light", 0.0), ("loaded", 45.0)):
        hand = _otter_by_hand(mp)
        for k, v in hand.items():
            assert ev[name][k] == pytest.approx(v, rel=1e-12), (name, k)
        # the engine's linearisation gives the same periods (eigenvalues ±iω)
        assert ev["eigen_periods"][name]["T_roll"] == pytest.approx(hand["T_roll"], rel=1e-9)
        assert ev["eigen_periods"][name]["T_pitch"] == pytest.approx(hand["T_pitch"], rel=1e-9)
    assert ev["light"]["draft"] == pytest.approx(0.134, abs=5e-4)  # otter.m: T = 13.4 cm at mp = 0
    # load changes both periods noticeably
    assert ev["period_change"]["T_roll"] > 0.03 and ev["period_change"]["T_pitch"] > 0.02


def test_4a_sea_state_only_through_added_mass(res):
    sea = res["4a"]["evidence"]["sea_state"]["light"]
    light = res["4a"]["evidence"]["light"]
    periods = [v["T_roll"] for v in sea["at_sea_state_peak"].values()]
    assert abs(periods[0] - periods[1]) > 0.01  # A44(ω_p) differs between the sea states
    # the resonance condition ω²(I + A(ω)) = C holds, and has no sea-state input
    w = sea["omega_resonance"]
    k = problem4.A44_MODEL
    b = (sea["A44_0"] - sea["A44_inf"]) * k["omega_r"] ** 2
    A = sea["A44_inf"] + b * (k["omega_r"] ** 2 - w**2) / (
        (k["omega_r"] ** 2 - w**2) ** 2 + (2 * k["zeta_r"] * k["omega_r"] * w) ** 2)
    assert w**2 * (light["I_x"] + A) == pytest.approx(light["C44"], rel=1e-10)
    assert sea["T_roll_resonance"] == pytest.approx(2 * np.pi / w)


def test_radiation_kernel_limits_and_passivity():
    w = np.linspace(0, 200, 2001)
    A, B = hydro.radiation_added_mass(w, 2.0, 5.0, 8.0, 0.7)
    assert A[0] == pytest.approx(5.0) and B[0] == 0.0
    assert hydro.radiation_added_mass(1e6, 2.0, 5.0, 8.0, 0.7)[0] == pytest.approx(2.0, abs=1e-6)
    assert np.all(B >= 0)


def test_4b_slipstream_lift_by_hand(res):
    ev = res["4b"]["evidence"]
    T, D, A_R, delta = 2.5e5, 2.6, 5.0, math.radians(20.0)
    Vs = math.sqrt(8 * T / (RHO * math.pi * D**2))
    CLa = 1.8 * math.pi * 1.6 / (1.8 + math.sqrt(1.6**2 + 4))
    assert ev["V_slip"] == pytest.approx(Vs, rel=1e-12)
    assert ev["lift"] == pytest.approx(0.5 * RHO * A_R * CLa * delta * Vs**2, rel=1e-12)
    assert ev["lift"] > 1e5 and ev["lift_no_propeller"] == 0.0


def test_4c_pd_leaves_d_over_kp_pid_removes_it(res):
    ev = res["4c"]["evidence"]
    T, K, wn, d = 22.0, 0.1, 0.1, math.radians(2.0)
    Kp, Kd = T * wn**2 / K, (2 * wn * T - 1) / K
    Ki = wn * Kp / 10
    assert (ev["Kp"], ev["Kd"], ev["Ki"]) == pytest.approx((Kp, Kd, Ki))
    assert ev["e_ss_closed_form"] == pytest.approx(d / Kp)
    assert ev["e_final_PD"] == pytest.approx(d / Kp, rel=1e-8)
    assert ev["psi_equilibrium_PD"] == pytest.approx(d / Kp, rel=1e-10)
    assert ev["delta_final_PD"] == pytest.approx(-d, rel=1e-8)  # the rudder cancels d
    assert abs(ev["e_final_PID"]) < 1e-8 * d
    # the other reading (ERRATA 23): an additive output step is rejected by PD
    assert abs(ev["output_reading"]["y_final_PD"]) < 1e-8 * d
    assert ev["output_reading"]["psi_final_PD"] == pytest.approx(-d, rel=1e-8)
    # closed-loop poles against the characteristic polynomials
    assert np.sort_complex(np.roots([T, 1 + K * Kd, K * Kp])) == pytest.approx(ev["poles_PD"],
                                                                                abs=1e-6)
    assert np.sort_complex(np.roots([T, 1 + K * Kd, K * Kp, K * Ki])) == pytest.approx(
        ev["poles_PID"], abs=1e-9)


def test_4c_refuses_negative_kd():
    with pytest.raises(DesignError, match="omega_n_4c"):
        problem4.solve({"omega_n_4c": 0.01})


def test_4d_hmh_by_hand(res):
    ev = res["4d"]["evidence"]
    a = 0.8
    MA = np.asarray(ev["M_A"])
    r = np.array([-a, 0.0, 0.0])
    S = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
    H = np.block([[np.eye(3), S.T], [np.zeros((3, 3)), np.eye(3)]])
    assert np.asarray(ev["M_A_moved"]) == pytest.approx(H.T @ MA @ H, rel=1e-12, abs=1e-12)
    A22, A33, A55, A66 = MA[1, 1], MA[2, 2], MA[4, 4], MA[5, 5]
    M2 = np.asarray(ev["M_A_moved"])
    assert M2[1, 5] == pytest.approx(-a * A22) and M2[2, 4] == pytest.approx(a * A33)
    assert M2[5, 5] == pytest.approx(A66 + a**2 * A22)
    assert M2[4, 4] == pytest.approx(A55 + a**2 * A33)
    assert ev["max_abs_change"] > 1.0
    ke = ev["kinetic_energy"]
    assert ke["at_centre"] == pytest.approx(ke["at_nose"], rel=1e-12)


def test_spheroid_k_factors_lamb_table():
    s = hydro.spheroid_added_mass(10.0, 1.0)  # Lamb (1932): a/b = 10 -> k1 = 0.021, k2 = 0.960
    assert s["k1"] == pytest.approx(0.021, abs=5e-4)
    assert s["k2"] == pytest.approx(0.960, abs=5e-4)
    assert s["m"] == pytest.approx(4 / 3 * math.pi * RHO * 10.0)


def test_4e_munk_eigenvalue_by_hand(res):
    ev = res["4e"]["evidence"]
    U, a, b = 1.5, 0.8, 0.095
    e = math.sqrt(1 - (b / a) ** 2)
    lg = math.log((1 + e) / (1 - e))
    al = 2 * (1 - e**2) / e**3 * (lg / 2 - e)
    be = 1 / e**2 - (1 - e**2) / (2 * e**3) * lg
    k1, k2 = al / (2 - al), be / (2 - be)
    kp = e**4 * (be - al) / ((2 - e**2) * (2 * e**2 - (2 - e**2) * (be - al)))
    m = 4 / 3 * math.pi * RHO * a * b**2
    Iz = m * (a**2 + b**2) / 5
    Xud, Yvd, Nrd = -k1 * m, -k2 * m, -kp * Iz
    Yv, Nr = -(m - Yvd) / 1.0, -(Iz - Nrd) / 1.0
    # sway-yaw block of the linear manoeuvring model with the Munk moment (Fossen 2021 Ch. 6)
    A = np.array([[Yv / (m - Yvd), -(m - Xud) * U / (m - Yvd)],
                  [-(Xud - Yvd) * U / (Iz - Nrd), Nr / (Iz - Nrd)]])
    lam = np.sort(np.linalg.eigvals(A).real)
    assert np.asarray(ev["A"])[1:, 1:] == pytest.approx(A, rel=1e-12)
    assert max(ev["eigenvalues"], key=lambda z: z.real).real == pytest.approx(lam[-1], rel=1e-10)
    assert lam[-1] > 0.5 and ev["max_real_part"] > 0
    assert ev["max_real_part_no_munk"] < 0
    assert ev["munk_coefficient"] == pytest.approx((Xud - Yvd) * U)


@pytest.mark.parametrize("name,value,rule", [
    ("payload_4a", 50.0, "45"), ("payload_4a", -1.0, ">= 0"), ("U_4e", 0.0, "> 0"),
    ("delta_deg_4b", 40.0, "stall"), ("nonsense", 1.0, "unknown"), ("d_4c", 0.0, "!= 0")])
def test_parameter_errors(name, value, rule):
    with pytest.raises(ParameterError, match=rule):
        problem4.solve({name: value})


@pytest.fixture(scope="module")
def report_run(res, tmp_path_factory):
    """``problem4_report.report`` run once for the two report tests, its figures recorded.
    Returns (markdown, saved, folder)."""
    from report_figures import report_once

    folder = tmp_path_factory.mktemp("p4_report")
    md, saved = report_once(problem4_report, res, folder)
    return md, saved, folder


def test_text_and_report(res, report_run):
    txt = problem4_report.text(res)
    for k, ans in (("4a", "YES"), ("4b", "YES"), ("4c", "NO"), ("4d", "NO"), ("4e", "YES")):
        assert f"{k}  {ans}" in txt
    md, _, folder = report_run
    for k in ("4a", "4b", "4c", "4d", "4e"):
        assert f"### {k}" in md
    assert "ERRATA 23" in md and "ERRATA 24" in md
    for png in ("p4_periods.png", "p4_nomoto_disturbance.png"):
        assert (folder / png).stat().st_size > 1000
        assert f"figures/{png}" in md


def test_report_uses_result_data_and_the_parallel_report_matches(res, tmp_path, monkeypatch):
    import sys

    from gnc_sym import report as rp

    if not sys.platform.startswith("linux"):
        pytest.skip("the parallel report forks (Linux only)")
    assert set(res.data["payload_sweep"]) == {"payload", "T_roll", "T_pitch"}
    assert "payload_sweep" not in json.dumps(to_jsonable(res))
    serial = rp._sections({"4": res}, tmp_path / "a")
    monkeypatch.setattr(rp, "_workers", lambda n: 2)   # a fork pool even for one section
    parallel = rp._sections({"4": res}, tmp_path / "b")
    assert parallel == serial
    assert (tmp_path / "b" / "p4_periods.png").stat().st_size > 1000
    broken = Result({"params": {}}, data={"x": 1})   # data: so it goes to a worker
    with pytest.raises(KeyError):   # a section failing in a worker fails here, with its error
        rp._sections({"4": broken}, tmp_path / "b")


def test_report_figures_explain_themselves(res, report_run):
    from report_figures import check_report_figures

    md, saved, _ = report_run
    check_report_figures(problem4_report, res, None, None, ran=(md, saved))
    assert len(saved) == 2
