"""gnc-sym model | linearise | check (issue 15) against independent references.

- the UAV's longitudinal Jacobian at trim against central differences of an independent numpy
  implementation of Beard & McLain's longitudinal equations with the figures of
  shared/reference/aerosonde.md (typed here from that table; models/uav.py is not called);
- the cross-track A, b (and the integral-augmented A_a, b_a) against the exam's corrected closed
  forms (ERRATA 4), at parameters that are not the exam's;
- the checker against right and wrong derivations, the printed errata among them (ERRATA 1, 4);
- the JSON contracts' keys and the refusals (one line, exit 2).
"""
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy

from gnc_sym import checking
from gnc_sym.cli import main
from gnc_sym.errors import DesignError, ParameterError
from gnc_sym.model import Model
from gnc_sym.models import registry
from gnc_sym.trim import trim

_beside = Path(sys.executable).with_name("gnc-sym")
EXE = str(_beside) if _beside.exists() else shutil.which("gnc-sym")


def cli(capsys, *args):
    rc = main(list(args))
    out = capsys.readouterr()
    return rc, out.out, out.err


def cli_json(capsys, *args):
    rc, out, err = cli(capsys, *args, "--json")
    assert rc == 0, err
    return json.loads(out)


# --------------------------------------------------------------------------------------------------
# an independent longitudinal model (Beard & McLain 2012, §4.2-4.3, §5.1; aerosonde.md figures)
# --------------------------------------------------------------------------------------------------

AERO = dict(m=13.5, Jy=1.135, S=0.55, b=2.8956, c=0.18994, S_prop=0.2027, e=0.9, rho=1.2682,
            g=9.81, k_motor=80.0, C_prop=1.0, M=50.0, alpha0=0.4712, C_L0=0.28, C_m0=-0.02338,
            C_Lalpha=3.45, C_malpha=-0.38, C_Lq=0.0, C_Dq=0.0, C_mq=-3.6, C_Ldelta_e=-0.36,
            C_Ddelta_e=0.0, C_mdelta_e=-0.5, C_Dp=0.0437)


def longitudinal(x, uin, P=AERO):
    """[u, w, q, theta, h]' for v = p = r = phi = 0 (wings level, no wind), numpy only."""
    u, w, q, th, _h = x
    de, dt = uin
    Va = math.hypot(u, w)
    al = math.atan2(w, u)
    e1 = math.exp(-P["M"] * (al - P["alpha0"]))
    e2 = math.exp(P["M"] * (al + P["alpha0"]))
    sig = (1 + e1 + e2) / ((1 + e1) * (1 + e2))
    lin = P["C_L0"] + P["C_Lalpha"] * al
    CL = (1 - sig) * lin + sig * 2 * np.sign(al) * math.sin(al) ** 2 * math.cos(al)
    AR = P["b"] ** 2 / P["S"]
    CD = P["C_Dp"] + lin ** 2 / (math.pi * P["e"] * AR)
    sa, cal = math.sin(al), math.cos(al)
    CX, CZ = -CD * cal + CL * sa, -CD * sa - CL * cal
    CXq, CZq = -P["C_Dq"] * cal + P["C_Lq"] * sa, -P["C_Dq"] * sa - P["C_Lq"] * cal
    CXde = -P["C_Ddelta_e"] * cal + P["C_Ldelta_e"] * sa
    CZde = -P["C_Ddelta_e"] * sa - P["C_Ldelta_e"] * cal
    k = P["rho"] * Va ** 2 * P["S"] / (2 * P["m"])
    cq = P["c"] * q / (2 * Va)
    udot = (-q * w - P["g"] * math.sin(th) + k * (CX + CXq * cq + CXde * de)
            + P["rho"] * P["S_prop"] * P["C_prop"] / (2 * P["m"])
            * ((P["k_motor"] * dt) ** 2 - Va ** 2))
    wdot = q * u + P["g"] * math.cos(th) + k * (CZ + CZq * cq + CZde * de)
    qdot = (P["rho"] * Va ** 2 * P["S"] * P["c"] / (2 * P["Jy"])
            * (P["C_m0"] + P["C_malpha"] * al + P["C_mq"] * cq + P["C_mdelta_e"] * de))
    return np.array([udot, wdot, qdot, q, u * math.sin(th) - w * math.cos(th)])


def central_jacobian(f, z0, rel=1e-5):
    z0 = np.asarray(z0, float)
    f0 = f(z0)
    J = np.zeros((f0.size, z0.size))
    for j in range(z0.size):
        h = rel * max(1.0, abs(z0[j]))
        zp, zm = z0.copy(), z0.copy()
        zp[j] += h
        zm[j] -= h
        # Richardson: two step sizes, O(h^4)
        d1 = (f(zp) - f(zm)) / (2 * h)
        zp2, zm2 = z0.copy(), z0.copy()
        zp2[j] += 2 * h
        zm2[j] -= 2 * h
        d2 = (f(zp2) - f(zm2)) / (4 * h)
        J[:, j] = (4 * d1 - d2) / 3
    return J


LON_X, LON_U = ["u", "w", "q", "theta", "h"], ["delta_e", "delta_t"]


def _lon_check(A, B, xd, ud):
    x = [xd[n] for n in LON_X]
    u = [ud[n] for n in LON_U]
    # the trim is a trim of the independent model too: level flight, u' = w' = q' = h' = 0
    assert np.abs(longitudinal(x, u)).max() < 1e-8
    Afd = central_jacobian(lambda z: longitudinal(z, u), x)
    Bfd = central_jacobian(lambda z: longitudinal(x, z), u)
    for M, Mfd in ((np.asarray(A), Afd), (np.asarray(B), Bfd)):
        scale = np.abs(Mfd).max()
        np.testing.assert_allclose(M, Mfd, rtol=1e-6, atol=1e-9 * scale)


def test_uav_longitudinal_jacobian_at_trim_by_cli(capsys):
    out = cli_json(capsys, "linearise", "aerosonde", "--trim", "--set", "Va=30", "--states",
                   ",".join(LON_X), "--inputs", ",".join(LON_U))["linearise"]
    assert out["states"] == LON_X and out["inputs"] == LON_U
    assert np.array(out["A"]).shape == (5, 5) and np.array(out["B"]).shape == (5, 2)
    assert math.isclose(math.hypot(out["x0"]["u"], out["x0"]["w"]), 30.0, rel_tol=1e-12)
    _lon_check(out["A"], out["B"], out["x0"], out["u0"])
    # poles: eigenvalues of A (numpy, independent of the CLI's eigen-solver call order)
    ev = np.sort_complex(np.linalg.eigvals(np.array(out["A"])))
    got = np.sort_complex(np.array([complex(*p) for p in out["poles"]]))
    np.testing.assert_allclose(got, ev, atol=1e-9)


@pytest.mark.parametrize("Va", [21.0, 42.0])
def test_uav_longitudinal_jacobian_at_other_trims(Va):
    x, u = registry.solve_trim("aerosonde", tparams={"Va": Va})
    m = registry.build("aerosonde")
    lin = checking.linearisation(m, x, u, states=LON_X, inputs=LON_U)
    _lon_check(lin["A"], lin["B"], lin["x0"], lin["u0"])


def test_generic_trim_finds_the_uav_trim_by_other_equations():
    """gnc_sym.trim (u, w, theta free; V_a = Va as an output equation) agrees with uav.trim
    (alpha parametrised) and with the independent numpy model."""
    m = registry.build("aerosonde")
    tp = trim(m, free=["u", "w", "theta", "delta_e", "delta_t"], residuals=["u", "w", "q", "h"],
              outputs={"V_a": 27.0}, fixed={"h": 50.0},
              guess={"u": 27.0, "theta": 0.05, "delta_t": 0.5})
    d = tp.as_dict()
    xs = [d["x"][n] for n in LON_X]
    us = [d["u"][n] for n in LON_U]
    assert np.abs(longitudinal(xs, us)).max() < 1e-8
    assert math.isclose(math.hypot(xs[0], xs[1]), 27.0, rel_tol=1e-12)
    x2, u2 = registry.solve_trim("aerosonde", tparams={"Va": 27.0})
    np.testing.assert_allclose(tp.u, u2, atol=1e-9)


def test_uav_trim_that_does_not_exist_is_refused(capsys):
    rc, out, err = cli(capsys, "linearise", "aerosonde", "--trim", "--set", "Va=8")
    assert rc == 2 and "Va = 8" in err and len(err.strip().splitlines()) == 1


def test_generic_trim_refuses_by_name():
    m = Model("no_rest")
    x = m.state("x")
    uu = m.input("u")
    m.set_dynamics(x=x ** 2 + 1 + 0 * uu)
    with pytest.raises(DesignError, match="no trim of model 'no_rest'"):
        trim(m, free=["x"])
    with pytest.raises(ParameterError, match="as many"):
        trim(m, free=["x", "u"])
    with pytest.raises(ParameterError, match="'y'"):
        trim(m, free=["y"])


# --------------------------------------------------------------------------------------------------
# cross-track: the exam's (corrected) closed forms
# --------------------------------------------------------------------------------------------------

T_, K_, U_ = sympy.symbols("T K U")
A_EXAM = sympy.Matrix([[0, U_, 0], [0, 0, 1], [0, 0, -1 / T_]])
B_EXAM = sympy.Matrix([0, 0, K_ / T_])
A_AUG = sympy.Matrix([[0, 1, 0, 0], [0, 0, U_, 0], [0, 0, 0, 1], [0, 0, 0, -1 / T_]])
B_AUG = sympy.Matrix([0, 0, 0, K_ / T_])   # ERRATA 4: four rows


def _same(strings, expected):
    M = sympy.Matrix([[sympy.sympify(s) for s in row] for row in strings])
    assert M.shape == expected.shape
    assert sympy.simplify(M - expected) == sympy.zeros(*expected.shape)


def test_cross_track_symbolic_is_the_exam_closed_form(capsys):
    out = cli_json(capsys, "linearise", "cross-track", "--symbolic")["linearise"]
    assert out["states"] == ["y_e", "psi", "r"] and out["inputs"] == ["delta"]
    _same(out["A"], A_EXAM)
    _same(out["B"], B_EXAM)
    out = cli_json(capsys, "linearise", "cross-track-integral", "--symbolic")["linearise"]
    assert out["states"] == ["z", "y_e", "psi", "r"]
    _same(out["A"], A_AUG)
    _same(out["B"], B_AUG)


def test_cross_track_numeric_matches_closed_form_at_other_parameters(capsys):
    T, K, U = 37.5, -0.07, 3.25
    out = cli_json(capsys, "linearise", "cross-track", "--set", f"T={T}", "--set", f"K={K}",
                   "--set", f"U={U}", "--at", "r=0.01")["linearise"]
    sub = {T_: T, K_: K, U_: U}
    np.testing.assert_allclose(out["A"], np.array(A_EXAM.subs(sub), float), rtol=1e-12)
    np.testing.assert_allclose(out["B"], np.array(B_EXAM.subs(sub), float), rtol=1e-12)
    assert out["x0"] == {"y_e": 0.0, "psi": 0.0, "r": 0.01}
    assert out["params"]["T"] == T
    np.testing.assert_allclose(sorted(p[0] for p in out["poles"]), [-1 / T, 0, 0], atol=1e-15)


def test_cross_track_trim_along_a_rotated_path(capsys):
    """Straight-line trim with chi_p = 0.7: psi* = chi_p, so A[0,1] = U cos(psi* - chi_p) = U."""
    out = cli_json(capsys, "linearise", "cross-track", "--trim", "--set", "chi_p=0.7",
                   "--set", "U=4")["linearise"]
    assert math.isclose(out["x0"]["psi"], 0.7, abs_tol=1e-12)
    assert out["u0"]["delta"] == pytest.approx(0.0, abs=1e-14)
    assert out["A"][0][1] == pytest.approx(4.0, rel=1e-12)
    # off the trim, at psi = 0: U cos(0.7)
    out = cli_json(capsys, "linearise", "cross-track", "--set", "chi_p=0.7", "--set",
                   "U=4")["linearise"]
    assert out["A"][0][1] == pytest.approx(4.0 * math.cos(0.7), rel=1e-12)


def test_subsystem_selects_and_orders(capsys):
    out = cli_json(capsys, "linearise", "cross-track", "--states", "r,psi", "--inputs",
                   "delta")["linearise"]
    T, K = 22.0, 0.1
    np.testing.assert_allclose(out["A"], [[-1 / T, 0], [1, 0]])
    np.testing.assert_allclose(out["B"], [[K / T], [0]])
    assert out["outputs"] == ["r", "psi"]


def test_heading_loop_closed_form(capsys):
    """Nomoto + PD: A = [[0, 1], [-K Kp/T, -(1 + K Kd)/T]] (exam 1f), poles double at -omega_n."""
    out = cli_json(capsys, "linearise", "heading-pd", "--symbolic")["linearise"]
    Kp, Kd = sympy.symbols("Kp Kd")
    _same(out["A"], sympy.Matrix([[0, 1], [-K_ * Kp / T_, -(1 + K_ * Kd) / T_]]))
    wn = 0.3 / math.sqrt(math.sqrt(2) - 1)   # ERRATA 9: omega_n = 0.466132
    for p in out["poles"]:
        assert complex(*p) == pytest.approx(-wn, abs=1e-6)


def test_latex_and_show(capsys):
    rc, out, _ = cli(capsys, "linearise", "cross-track", "--symbolic", "--latex")
    assert rc == 0 and r"- \frac{1}{T}" in out and r"\frac{K}{T}" in out
    d = cli_json(capsys, "model", "show", "cross-track")["model"]
    y, psi, r, chi, delta = sympy.symbols("y_e psi r chi_p delta")
    eq = {k: sympy.sympify(v) for k, v in d["equations"].items()}
    assert sympy.simplify(eq["y_e"] - U_ * sympy.sin(psi - chi)) == 0
    assert sympy.simplify(eq["r"] - (K_ * delta - r) / T_) == 0
    rc, out, _ = cli(capsys, "model", "show", "nomoto", "--latex", "--set", "T=20")
    assert rc == 0 and r"\dot{r}" in out and "20" in out and r"\begin{aligned}" in out


def test_model_list(capsys):
    d = cli_json(capsys, "model", "list")["models"]
    by = {m["name"]: m for m in d}
    assert {"nomoto", "path-following", "cross-track", "aerosonde", "vehicle"} <= set(by)
    assert [s["name"] for s in by["cross-track"]["states"]] == ["y_e", "psi", "r"]
    assert [s["name"] for s in by["cross-track"]["inputs"]] == ["delta"]
    a = by["aerosonde"]
    assert [s["name"] for s in a["states"]] == ["p_n", "p_e", "h", "u", "v", "w", "phi",
                                                "theta", "psi", "p", "q", "r"]
    assert [s["name"] for s in a["inputs"]] == ["delta_e", "delta_a", "delta_r", "delta_t"]
    assert [t["name"] for t in a["trim"]["params"]] == ["Va"]
    T = next(p for p in by["nomoto"]["params"] if p["name"] == "T")
    assert T["unit"] == "s" and T["domain"] == "positive" and T["default"] == 22.0
    rc, out, _ = cli(capsys, "model", "list")
    assert rc == 0 and "aerosonde" in out and "Va=35" in out


# --------------------------------------------------------------------------------------------------
# the checker: right and wrong derivations
# --------------------------------------------------------------------------------------------------

def test_check_right_derivation_is_equal(capsys):
    c = cli_json(capsys, "check", "cross-track", "--A", "[[0,U,0],[0,0,1],[0,0,-1/T]]",
                 "--B", "[0; 0; K/T]")["check"]
    assert set(c) == {"equal", "entries", "counterexample", "verdict", "max_rel_gap", "points",
                      "rtol", "atol"}
    assert c["equal"] is True and c["counterexample"] is None
    assert c["verdict"] == "identical" and c["max_rel_gap"] == 0
    assert len(c["entries"]) == 12
    assert set(c["entries"][0]) == {"matrix", "row", "col", "given", "model", "equal", "verdict",
                                    "max_rel_gap", "points"}
    # an equivalent form written differently is still equal (SymPy equivalence)
    c = cli_json(capsys, "check", "cross-track",
                 "--A", "[[0, U*(sin(psi)^2 + cos(psi)^2), 0], [0, 0, 1], [0, 0, -T/T^2]]")["check"]
    assert c["equal"] is True


def test_check_wrong_entry_gives_a_counterexample(capsys):
    c = cli_json(capsys, "check", "cross-track", "--A", "[[0,U,0],[0,0,1],[0,0,-T]]")["check"]
    assert c["equal"] is False
    bad = [e for e in c["entries"] if not e["equal"]]
    assert [(e["matrix"], e["row"], e["col"]) for e in bad] == [("A", 2, 2)]
    assert sympy.sympify(bad[0]["given"]) == -T_
    assert sympy.simplify(sympy.sympify(bad[0]["model"]) + 1 / T_) == 0
    ce = c["counterexample"]
    Tv = ce["point"]["T"]
    assert Tv > 0 and abs(-Tv - (-1 / Tv)) > 1e-6      # they really disagree there
    e = ce["entries"][0]
    assert e["given"] == pytest.approx(-Tv) and e["model"] == pytest.approx(-1 / Tv)
    rc, out, _ = cli(capsys, "check", "cross-track", "--A", "[[0,U,0],[0,0,1],[0,0,-T]]")
    assert rc == 0 and "NOT equal" in out and "A[2,2]" in out and "counterexample" in out


def test_check_printed_b_a_is_a_shape_error(capsys):
    """ERRATA 4: the printed b_a = [0; b] = [0; 0; K/T] is 3x1 for the 4-state x_a."""
    rc, out, err = cli(capsys, "check", "cross-track-integral", "--A",
                       "[[0,1,0,0],[0,0,U,0],[0,0,0,1],[0,0,0,-1/T]]", "--B", "[0; 0; K/T]")
    assert rc == 2 and "'B'" in err and "4x1" in err and "3x1" in err
    c = cli_json(capsys, "check", "cross-track-integral", "--A",
                 "[[0,1,0,0],[0,0,U,0],[0,0,0,1],[0,0,0,-1/T]]", "--B", "[0; 0; 0; K/T]")
    assert c["check"]["equal"] is True


def test_check_printed_E_dot_row_errata_1(capsys):
    """ERRATA 1: the printed dE/dt coefficient of v, cos(psi)cos(phi) + sin(phi)sin(phi)sin(psi)."""
    at = ["--at", "phi=0.3", "--at", "theta=0.2", "--at", "psi=0.4"]
    sub = ["--states", "E", "--inputs", "v"]
    printed = "[[cos(psi)*cos(phi) + sin(phi)*sin(phi)*sin(psi)]]"
    right = "[[cos(psi)*cos(phi) + sin(phi)*sin(theta)*sin(psi)]]"
    c = cli_json(capsys, "check", "kinematics-6dof", "--B", printed, *at, *sub)["check"]
    assert c["equal"] is False
    want = math.cos(0.4) * math.cos(0.3) + math.sin(0.3) * math.sin(0.2) * math.sin(0.4)
    assert c["entries"][0]["model"] == pytest.approx(want, rel=1e-12)
    c = cli_json(capsys, "check", "kinematics-6dof", "--B", right, *at, *sub)["check"]
    assert c["equal"] is True


def test_check_numeric_tolerance(capsys):
    T, K = 22.0, 0.1
    good = f"[[0,10,0],[0,0,1],[0,0,{-1 / T!r}]]"
    assert cli_json(capsys, "check", "cross-track", "--A", good)["check"]["equal"] is True
    off = f"[[0,10,0],[0,0,1],[0,0,{-1 / T * (1 + 1e-4)!r}]]"
    c = cli_json(capsys, "check", "cross-track", "--A", off)["check"]
    assert c["equal"] is False and c["counterexample"] is None
    c = cli_json(capsys, "check", "cross-track", "--A", off, "--rtol", "1e-3")["check"]
    assert c["equal"] is True
    # numbers at a trim: the UAV's B[q, delta_e] = rho Va^2 S c C_mde / (2 Jy) (independent formula)
    P = AERO
    x, _u = registry.solve_trim("aerosonde", tparams={"Va": 30.0})
    bq = P["rho"] * 30.0 ** 2 * P["S"] * P["c"] * P["C_mdelta_e"] / (2 * P["Jy"])
    c = cli_json(capsys, "check", "aerosonde", "--trim", "--set", "Va=30", "--states", "q",
                 "--inputs", "delta_e", "--B", f"[[{bq!r}]]")["check"]
    assert c["equal"] is True


def test_check_numeric_tolerance_scales_with_the_entry_magnitude():
    """|given - model| <= atol + rtol |model| (rtol 1e-6, atol 1e-9): b = K/T of the Nomoto
    model at 1e-8 and at 1e6. 2e-8 against 1e-8 differs (a tolerance of rtol alone, or rtol
    times 1 rather than |model|, calls them equal); 1e6 + 0.5 against 1e6 is equal (within
    rtol |model| = 1) and 1e6 + 2 is not (an absolute tolerance alone says so only by chance)."""
    from gnc_sym.models import ship

    m = ship.nomoto()

    def equal(b, K):
        return checking.check_linearisation(m, {"B": f"[[{b!r}]]"}, [0.0], [0.0],
                                            p={"T": 1.0, "K": K})["check"]["equal"]

    assert equal(1e-8, 1e-8) is True
    assert equal(2e-8, 1e-8) is False
    assert equal(1e-8 + 5e-10, 1e-8) is True        # within atol
    assert equal(1e-8 + 2e-9, 1e-8) is False        # beyond atol + rtol |b| = 1.00000001e-9
    assert equal(1e6 + 0.5, 1e6) is True
    assert equal(1e6 + 2.0, 1e6) is False
    assert equal(-1e6 - 0.5, -1e6) is True           # |model|, not model
    assert equal(-1e6 - 2.0, -1e6) is False
    c = checking.check_linearisation(m, {"B": "[[1.001e6]]"}, [0.0], [0.0], p={"T": 1.0, "K": 1e6},
                                     rtol=1e-2)["check"]
    assert c["equal"] is True                        # the rtol given is the one used
    assert c["entries"][0]["model"] == 1e6 and c["entries"][0]["given"] == 1.001e6


def test_check_symbolic_against_the_model_parameters(capsys):
    """Symbols the model holds numerically (--set) are numbers on both sides."""
    c = cli_json(capsys, "check", "cross-track", "--set", "T=5", "--A",
                 "[[0,U,0],[0,0,1],[0,0,-0.2]]", "--B", "[0,0,K/5]")["check"]
    assert c["equal"] is True
    c = cli_json(capsys, "check", "cross-track", "--set", "T=5", "--B", "[0,0,K/4]")["check"]
    assert c["equal"] is False and c["counterexample"]["point"].keys() == {"K"}


def test_parse_is_safe():
    syms = {"U": sympy.Symbol("U")}
    for text in ["__import__('os').system('true')", "U.__class__", "(lambda: 1)()",
                 "[U for U in (1,)]", "open('x')", "sin(x=1)", "U[0]"]:
        with pytest.raises(ParameterError):
            checking.parse_matrix(text, syms, "A")
    assert checking.parse_matrix("[[U^2, 0.5]]", syms, "A") == sympy.Matrix(
        [[sympy.Symbol("U") ** 2, sympy.Rational(1, 2)]])


# --------------------------------------------------------------------------------------------------
# JSON contract and bad input
# --------------------------------------------------------------------------------------------------

def test_linearise_json_keys_exactly(capsys):
    d = cli_json(capsys, "linearise", "nomoto")
    assert list(d) == ["linearise"]
    assert set(d["linearise"]) == {"model", "states", "inputs", "outputs", "x0", "u0", "params",
                                   "A", "B", "C", "D", "poles"}
    assert d["linearise"]["model"] == "nomoto"


@pytest.mark.parametrize("args,needle", [
    (["linearise", "no-such-model"], "'model'"),
    (["check", "no-such-model", "--A", "[[1]]"], "'model'"),
    (["model", "show", "no-such-model"], "'model'"),
    (["linearise", "cross-track", "--states", "y_e,bogus"], "'bogus'"),
    (["linearise", "cross-track", "--inputs", "rudder"], "'rudder'"),
    (["linearise", "cross-track", "--at", "bogus=1"], "'bogus'"),
    (["linearise", "cross-track", "--at", "psi=abc"], "'psi': must be a number"),
    (["linearise", "cross-track", "--x0", "0,0"], "'x0': must have 3 entries"),
    (["linearise", "cross-track", "--u0", "0,0"], "'u0': must have 1 entries"),
    (["linearise", "cross-track", "--set", "T=-1"], "'T': must be > 0"),
    (["linearise", "cross-track", "--set", "Q=1"], "'Q': unknown parameter"),
    (["linearise", "aerosonde", "--trim", "--set", "Va=6"], "no wings-level trim at Va = 6"),
    (["linearise", "aerosonde", "--trim", "--set", "Va=-6"], "'Va': must be > 0"),
    (["linearise", "kinematics-6dof", "--trim"], "defines no trim"),
    (["linearise", "aerosonde", "--at", "h=100"], "no finite linearisation"),  # V_a = 0 there
    (["check", "cross-track", "--A", "[[0,U,0],[0,0,1]]"], "'A': must be 3x3"),
    (["check", "cross-track", "--A", "[[0,U,0],[0,0,1],[0,0,-1/T]"], "'A': cannot be parsed"),
    (["check", "cross-track", "--A", "[[0,U,0],[0,0,1],[0,0,-1/Q]]"], "unknown symbol 'Q'"),
    (["check", "cross-track", "--B", "[0,0,os.system(1)]"], "'B'"),
    (["check", "cross-track"], "give at least one"),
])
def test_bad_input_one_line_exit_2(args, needle, capsys):
    rc, out, err = cli(capsys, *args)
    assert rc == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], err
    assert "Traceback" not in err


def test_console_script_refuses_in_one_line(tmp_path):
    assert EXE, "the gnc-sym console script is not installed"
    p = subprocess.run([EXE, "check", "cross-track-integral", "--B", "[0;0;K/T]"],
                       capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "'B'" in p.stderr
    p = subprocess.run([EXE, "check", "cross-track", "--A", "[[0,U,0],[0,0,1],[0,0,-T]]",
                        "--json"], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert p.returncode == 0 and json.loads(p.stdout)["check"]["equal"] is False


def test_python_api_and_registration():
    """registry.check / registry.linearise are the CLI from Python; a new model is one register
    call; a lazy entry whose module does not exist is not listed and is refused by name."""
    res = registry.check("cross-track", {"A": "[[0,U,0],[0,0,1],[0,0,-1/T]]"})
    assert res["check"]["equal"] is True
    lin = registry.linearise("heading-pd", trim=True, p={"psi_d": 0.3})
    assert lin["x0"]["psi"] == pytest.approx(0.3, abs=1e-12)
    with pytest.raises(ParameterError, match="'Va'"):   # an explicit point takes no trim value
        registry.linearise("aerosonde", at={"h": 100.0}, tparams={"Va": 30})
    # with no point the UAV's default point is its trim (V_a = 0 is no operating point)
    x0 = registry.linearise("aerosonde", tparams={"Va": 30})["x0"]
    assert math.sqrt(x0["u"] ** 2 + x0["v"] ** 2 + x0["w"] ** 2) == pytest.approx(30, rel=1e-9)

    def tank():
        m = Model("tank")
        h = m.state("h", unit="m")
        q = m.input("q_in", unit="m^3/s")
        a = m.param("a", 2.0, unit="m^2", domain="positive")
        k = m.param("k", 0.5, unit="m^2.5/s", domain="positive")
        m.set_dynamics(h=(q - k * h ** 0.5) / a)
        return m

    try:
        registry.register("tank-test", tank, "a draining tank", trim=registry.TrimSpec(
            "steady level h for the given inflow: h from h_dot = 0", free=["h"], residuals=["h"]))
        # trim at q_in = 0.25: sqrt(h) = q/k -> h = 0.25; A = -k/(2 a sqrt(h)) = -1/4
        lin = registry.linearise("tank-test", trim=True, at={"q_in": 0.25, "h": 1.0})
        assert lin["x0"]["h"] == pytest.approx(0.25, rel=1e-10)
        assert lin["A"][0, 0] == pytest.approx(-0.5 / (2 * 2.0 * 0.5), rel=1e-9)
        registry.register("not-yet", None, "a model still being written",
                          lazy="gnc_sym.models.nope:f")
        assert "not-yet" not in registry.names() and "tank-test" in registry.names()
        with pytest.raises(ParameterError, match="not installed yet"):
            registry.entry("not-yet")
    finally:
        registry.unregister("tank-test")
        registry.unregister("not-yet")


def test_uav_altitude_loop_trim_and_poles(capsys):
    """The uav-altitude closed loop (registered by the CLI) trimmed by the generic trim: level flight
    at h_d with V_a = V_ref, the plant's own level trim at V_ref (independent: uav.trim solves the
    open-loop problem), and every mode except the three unobserved integrators (p_n, p_e, psi)
    stable."""
    out = cli_json(capsys, "linearise", "uav-altitude-loop", "--trim", "--set", "h_d=220",
                   "--set", "V_ref=30")["linearise"]
    x = out["x0"]
    # h settles within a millimetre of h_d: the law is built on the small-angle h' = u theta - w,
    # the plant has h' = u sin(theta) - w cos(theta), so z1 keeps an offset of order u theta^3/6
    assert x["h"] == pytest.approx(220.0, abs=1e-2) and x["h_ref"] == pytest.approx(220.0)
    assert math.hypot(x["u"], x["w"]) == pytest.approx(30.0, rel=1e-10)
    xo, uo = registry.solve_trim("aerosonde", tparams={"Va": 30.0})
    assert x["theta"] == pytest.approx(xo[7], abs=1e-8)
    # the throttle feed-forward stays the 35 m/s trim's: the PI integral xi_V takes up the rest
    assert abs(x["xi_V"]) > 1e-3
    # the independent numpy model is at rest there too (with the open-loop trim's commands)
    assert np.abs(longitudinal([x[n] for n in LON_X], [uo[0], uo[3]])).max() < 1e-6
    poles = np.array([complex(*p) for p in out["poles"]])
    assert np.sum(np.abs(poles) < 1e-9) == 3
    assert np.all(poles[np.abs(poles) >= 1e-9].real < 0)


def test_check_the_exam_c_with_an_output_row(capsys):
    """y_e = c^T x with c = [1, 0, 0]^T (exam 1c); the model declares no outputs, so y = x and
    --outputs picks the row."""
    c = cli_json(capsys, "check", "cross-track", "--outputs", "y_e", "--C", "[1, 0, 0]")["check"]
    assert c["equal"] is True and len(c["entries"]) == 3
    c = cli_json(capsys, "check", "cross-track-integral", "--outputs", "y_e",
                 "--C", "[0, 1, 0, 0]")["check"]   # c_a of 1d (correct, ERRATA 5)
    assert c["equal"] is True
    c = cli_json(capsys, "check", "cross-track-integral", "--outputs", "y_e",
                 "--C", "[1, 0, 0, 0]")["check"]
    assert c["equal"] is False
    out = cli_json(capsys, "linearise", "aerosonde", "--trim", "--outputs", "alpha,V_a",
                   "--states", "u,w", "--inputs", "delta_t")["linearise"]
    assert out["outputs"] == ["alpha", "V_a"]
    u, w = out["x0"]["u"], out["x0"]["w"]
    Va2 = u * u + w * w   # alpha = atan2(w, u), V_a = |(u, w)|: gradients by hand
    np.testing.assert_allclose(out["C"], [[-w / Va2, u / Va2], [u / Va2 ** 0.5, w / Va2 ** 0.5]],
                               rtol=1e-12)
    rc, _out, err = cli(capsys, "linearise", "cross-track", "--outputs", "bogus")
    assert rc == 2 and "'bogus'" in err


# Fossen (2021) eq. 2.18, R = Rz(psi) Ry(theta) Rx(phi), typed here from the book
_R = [["cos(psi)*cos(theta)", "-sin(psi)*cos(phi) + cos(psi)*sin(theta)*sin(phi)",
       "sin(psi)*sin(phi) + cos(psi)*cos(phi)*sin(theta)"],
      ["sin(psi)*cos(theta)", "cos(psi)*cos(phi) + sin(phi)*sin(theta)*sin(psi)",
       "-cos(psi)*sin(phi) + sin(theta)*sin(psi)*cos(phi)"],
      ["-sin(theta)", "cos(theta)*sin(phi)", "cos(theta)*cos(phi)"]]


def _vehicle_A(R):
    # REMUS 100 (Prestero 2001): m = 299 N / g, X_udot = -0.93, Y_vdot = Z_wdot = -35.5 kg,
    # linear damping at u0 = 1.5 m/s: 1.62 u0, 28.6 u0, 28.6 u0 kg/s
    m = 299.0 / 9.81
    d = [-(1.62 * 1.5) / (m + 0.93), -(28.6 * 1.5) / (m + 35.5), -(28.6 * 1.5) / (m + 35.5)]
    rows = [["0", "0", "0", *R[i]] for i in range(3)]
    rows += [["0"] * 3 + [repr(d[i]) if j == i else "0" for j in range(3)] for i in range(3)]
    return "[" + ",".join("[" + ",".join(r) + "]" for r in rows) + "]"


def test_check_problem3_A_t_with_the_attitude_as_symbols(capsys):
    """Exam 3c: A(t) = [[0, R(Theta)], [0, -M^-1 D]] with Theta measured (model parameters, so
    symbols); the rotation entries by SymPy equivalence, the damping entries as numbers."""
    c = cli_json(capsys, "check", "vehicle", "--A", _vehicle_A(_R))["check"]
    assert c["equal"] is True, [e for e in c["entries"] if not e["equal"]]
    wrong = [row[:] for row in _R]
    wrong[1][1] = "cos(psi)*cos(phi) + sin(phi)*sin(phi)*sin(psi)"   # the ERRATA 1 slip
    c = cli_json(capsys, "check", "vehicle", "--A", _vehicle_A(wrong))["check"]
    bad = [(e["matrix"], e["row"], e["col"]) for e in c["entries"] if not e["equal"]]
    assert bad == [("A", 1, 4)]
    pt = c["counterexample"]["point"]
    phi, th, ps = pt["phi"], pt["theta"], pt["psi"]
    given = math.cos(ps) * math.cos(phi) + math.sin(phi) ** 2 * math.sin(ps)
    right = math.cos(ps) * math.cos(phi) + math.sin(phi) * math.sin(th) * math.sin(ps)
    assert abs(given - right) > 1e-6
    e = c["counterexample"]["entries"][0]
    assert e["given"] == pytest.approx(given) and e["model"] == pytest.approx(right)


def test_los_loop_closed_form_and_poles_along_any_path(capsys):
    """Cross-track + lookahead LOS + PD: with psi_d = chi_p + atan(-y_e/Delta),
    A = [[0, U, 0], [0, 0, 1], [-K Kp/(T Delta), -K Kp/T, -(1 + K Kd)/T]] (by hand), and at the
    straight-line trim along chi_p = 2.5 the poles are the roots of
    s^3 + (1 + K Kd)/T s^2 + K Kp/T s + K Kp U/(T Delta) (numpy.roots)."""
    out = cli_json(capsys, "linearise", "ship-los-loop", "--symbolic")["linearise"]
    Kp, Kd, Dl = sympy.symbols("Kp Kd Delta")
    _same(out["A"], sympy.Matrix([[0, U_, 0], [0, 0, 1],
                                  [-K_ * Kp / (T_ * Dl), -K_ * Kp / T_, -(1 + K_ * Kd) / T_]]))
    out = cli_json(capsys, "linearise", "ship-los-loop", "--trim", "--set", "chi_p=2.5",
                   "--set", "U=7")["linearise"]
    assert out["x0"]["psi"] == pytest.approx(2.5, abs=1e-12) and out["x0"]["y_e"] == 0.0
    P = out["params"]
    T, K, U, kp, kd, D = (P[n] for n in ("T", "K", "U", "Kp", "Kd", "Delta"))
    roots = np.roots([1, (1 + K * kd) / T, K * kp / T, K * kp * U / (T * D)])
    got = np.array([complex(*p) for p in out["poles"]])
    np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(roots), rtol=1e-9)


def test_default_point_of_the_uav_is_its_trim(capsys):
    """Issue 23: no options give an operating point. The UAV's zero state has V_a = 0 (no finite
    linearisation); its documented default point is the trim at Va = 35 m/s, h = 100 m."""
    d = cli_json(capsys, "linearise", "aerosonde")["linearise"]
    x = d["x0"]
    assert math.sqrt(x["u"] ** 2 + x["v"] ** 2 + x["w"] ** 2) == pytest.approx(35, rel=1e-9)
    assert x["h"] == 100 and np.all(np.isfinite(np.array(d["A"], float)))
    assert registry.describe("aerosonde")["default_point"] == "trim"
    assert registry.describe("nomoto")["default_point"] == "zero"
    d = cli_json(capsys, "linearise", "uav-altitude-loop")["linearise"]
    hd = registry.build("uav-altitude-loop").var("h_d").default
    assert d["x0"]["h"] == pytest.approx(hd) and d["x0"]["h_ref"] == pytest.approx(hd)
    d = cli_json(capsys, "linearise", "aerosonde", "--symbolic", "--states", "u,w")["linearise"]
    assert len(d["A"]) == 2 and len(d["A"][0]) == 2
