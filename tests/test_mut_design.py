"""Mutation-driven tests of gnc_sym/design.py (issue 24): closed forms worked by hand,
python-control and scipy as second opinions, and every refusal by its rule."""
import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla
import sympy as sp

from gnc_sym.derivation import Derivation
from gnc_sym.design import (bandwidth, bryson, check_matrix, check_poles, dlqe, dlqr,
                            is_weight_detectable, lqe, lqr, lqr_lmi, match_coefficients,
                            omega_n_from_bandwidth, place)
from gnc_sym.errors import DesignError, ParameterError

control = pytest.importorskip("control")

A2 = np.array([[0.0, 1.0], [0.0, 0.0]])       # double integrator
B2 = np.array([[0.0], [1.0]])


def test_check_matrix_rules():
    assert check_matrix("B", [1.0, 2.0], rows=2).shape == (2, 1)     # a row for a column
    with pytest.raises(ParameterError, match="'M': must be a matrix of numbers"):
        check_matrix("M", [["a", "b"]])
    with pytest.raises(ParameterError, match="'M': must be a non-empty 2-D matrix"):
        check_matrix("M", np.zeros((0, 2)))
    with pytest.raises(ParameterError, match="'M': must be a non-empty 2-D matrix"):
        check_matrix("M", np.zeros((2, 2, 2)))
    with pytest.raises(ParameterError, match=r"'M': must be square"):
        check_matrix("M", np.ones((2, 3)), square=True)
    assert check_matrix("M", np.ones((3, 3)), square=True).shape == (3, 3)
    with pytest.raises(ParameterError, match=r"'M': must be 2x3"):
        check_matrix("M", np.ones((2, 2)), rows=2, cols=3)
    with pytest.raises(ParameterError, match=r"must be 3x2"):
        check_matrix("M", np.ones((2, 2)), rows=3)
    with pytest.raises(ParameterError, match=r"M\[0,1\] = -inf"):
        check_matrix("M", [[1.0, -np.inf]])


def test_check_poles_rules():
    p = check_poles([-1 + 2j, -1 - 2j, -3], 3)
    assert p.dtype == complex and p.tolist() == [-1 + 2j, -1 - 2j, -3]
    with pytest.raises(ParameterError, match="3 poles needed"):
        check_poles([-1, -2], 3)
    with pytest.raises(ParameterError, match="must be finite"):
        check_poles([-1, np.nan], 2)
    with pytest.raises(ParameterError, match="must be numbers"):
        check_poles(["x", "y"], 2)
    with pytest.raises(ParameterError, match="no conjugate partner"):
        check_poles([-1 + 2j, -1 + 2j], 2)
    with pytest.raises(ParameterError, match="no conjugate partner"):
        check_poles([-1 + 2j, -1 - 2j, -1 + 2j, -5], 4)
    # a partner off by rounding (relative 1e-12) is a partner; by 1e-6 it is not
    check_poles([-1 + 2j, -1 - 2j * (1 + 1e-12)], 2)
    with pytest.raises(ParameterError, match="no conjugate partner"):
        check_poles([-1 + 2j, -1 - 2j * (1 + 1e-6)], 2)


def test_is_weight_detectable_by_hand():
    # Q = 0: detectable iff A is Hurwitz
    assert is_weight_detectable(np.diag([-1.0, -2.0]), np.zeros((2, 2)))
    assert not is_weight_detectable(np.diag([-1.0, 0.0]), np.zeros((2, 2)))
    # the unstable mode e2 weighted: yes; only the stable mode weighted: no
    assert is_weight_detectable(np.diag([-1.0, 1.0]), np.diag([0.0, 1.0]))
    assert not is_weight_detectable(np.diag([-1.0, 1.0]), np.diag([1.0, 0.0]))
    # the integrator (λ = 0, on the axis) must be weighted too
    assert not is_weight_detectable(np.diag([0.0, -1.0]), np.diag([0.0, 1.0]))
    # a weight 1e-6 of the norm is a weight; a round-off 1e-14 is not
    assert is_weight_detectable(np.diag([1.0, -1.0]), np.diag([1e-6, 1.0]))
    assert not is_weight_detectable(np.diag([1.0, -1.0]), np.diag([1e-14, 1.0]))
    assert is_weight_detectable(np.diag([1.0, -1.0]), np.diag([1e-14, 1.0]), rtol=1e-16)
    # stable but slightly: not tested (Re λ < 0): any Q
    assert is_weight_detectable(np.diag([-1e-3, -1.0]), np.diag([0.0, 1.0]))


def test_lqr_of_the_double_integrator_and_its_refusals():
    """Q = diag(q, 0), R = 1: K = [√q, √(2√q)] (by hand from the ARE)."""
    q = 4.0
    K, S, E = lqr(A2, B2, np.diag([q, 0.0]), 1.0)
    np.testing.assert_allclose(K, [[np.sqrt(q), np.sqrt(2 * np.sqrt(q))]], rtol=1e-12)
    np.testing.assert_allclose(S, S.T, atol=0)
    assert np.all(E.real < 0)
    with pytest.raises(DesignError, match="R must be positive definite"):
        lqr(A2, B2, np.eye(2), 0.0)
    with pytest.raises(DesignError, match="Q must be positive semidefinite"):
        lqr(A2, B2, np.diag([1.0, -1.0]), 1.0)
    with pytest.raises(DesignError, match="Q must be symmetric"):
        lqr(A2, B2, [[1.0, 0.5], [0.0, 1.0]], 1.0)
    with pytest.raises(DesignError, match="not stabilisable"):
        lqr(np.diag([1.0, -1.0]), [[0.0], [1.0]], np.eye(2), 1.0)
    with pytest.raises(DesignError, match=r"\(A, Q\) is not detectable"):
        lqr(A2, B2, np.diag([0.0, 1.0]), 1.0)
    # a weight on the boundary of semidefiniteness is accepted (eigenvalue 0 exactly)
    lqr(A2, B2, [[1.0, 1.0], [1.0, 1.0]], 1.0)
    # and R at 1e-13 of Q's scale is still positive definite by the rule (tol 1e-12 · max(1, ·))
    with pytest.raises(DesignError, match="R must be positive definite"):
        lqr(A2, B2, np.eye(2), 1e-13)


def test_lqr_lmi_equals_the_riccati_solution():
    K, S, E = lqr_lmi(A2, B2, np.diag([4.0, 0.0]), [[1.0]])
    np.testing.assert_allclose(K, [[2.0, 2.0]], rtol=1e-5)
    Sref = sla.solve_continuous_are(A2, B2, np.diag([4.0, 0.0]), [[1.0]])
    np.testing.assert_allclose(S, Sref, rtol=1e-5, atol=1e-6)
    # scaled weights (‖Q‖ = 1e3): the same gain as scipy's
    Q = np.diag([1e3, 10.0])
    K2, S2, _ = lqr_lmi(A2, B2, Q, [[2.0]])
    K2ref = np.linalg.solve([[2.0]], B2.T @ sla.solve_continuous_are(A2, B2, Q, [[2.0]]))
    np.testing.assert_allclose(K2, K2ref, rtol=1e-4)


def test_dlqr_dlqe_with_cross_terms_against_python_control():
    rng = np.random.default_rng(3)
    Ad = 0.5 * rng.normal(size=(3, 3))
    Bd = rng.normal(size=(3, 2))
    Q, R = np.diag([1.0, 2.0, 3.0]), np.diag([1.0, 0.5])
    N = 0.05 * rng.normal(size=(3, 2))
    ours, theirs = dlqr(Ad, Bd, Q, R, N), control.dlqr(Ad, Bd, Q, R, N)
    for a, b in zip(ours[:2], theirs[:2]):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.sort_complex(ours[2]), np.sort_complex(theirs[2]), rtol=1e-9)
    with pytest.raises(DesignError, match="dlqr: N must be 3x2"):
        dlqr(Ad, Bd, Q, R, np.zeros((2, 3)))
    # the scalar case by hand: x+ = a x + u, q = r = 1: S = a² S − a² S²/(S + 1) + 1
    a = 2.0
    K, S, E = dlqr([[a]], [[1.0]], [[1.0]], [[1.0]])
    s = (a * a + np.sqrt((a * a) ** 2 + 4)) / 2       # S² − a² S − 1 = 0
    assert S[0, 0] == pytest.approx(s, rel=1e-12)
    assert K[0, 0] == pytest.approx(a * s / (s + 1), rel=1e-12)
    assert abs(E[0]) < 1
    # dlqe: scalar by hand, x+ = a x + w, y = x + v, QN = RN = 1: P = a² P/(P + 1) + 1
    L, P, E = dlqe([[a]], [[1.0]], [[1.0]], [[1.0]], [[1.0]])
    p = (a * a + np.sqrt((a * a) ** 2 + 4)) / 2
    assert P[0, 0] == pytest.approx(p, rel=1e-12)
    assert L[0, 0] == pytest.approx(a * p / (p + 1), rel=1e-12)
    assert E[0] == pytest.approx(a - a * p / (p + 1), rel=1e-12)


def test_lqe_scalar_by_hand_and_dual_refusals():
    """ẋ = a x + w, y = x + v, QN = q, RN = r: P = r(a + √(a² + q/r)), L = P/r."""
    a, q, r = 1.5, 2.0, 0.5
    L, P, E = lqe([[a]], [[1.0]], [[1.0]], [[q]], [[r]])
    p = r * (a + np.sqrt(a * a + q / r))
    assert P[0, 0] == pytest.approx(p, rel=1e-12)
    assert L[0, 0] == pytest.approx(p / r, rel=1e-12)
    assert E[0] == pytest.approx(a - p / r, rel=1e-12)
    # with G = 2: the noise enters 4 q
    L2, P2, _ = lqe([[a]], [[2.0]], [[1.0]], [[q]], [[r]])
    assert P2[0, 0] == pytest.approx(r * (a + np.sqrt(a * a + 4 * q / r)), rel=1e-12)
    # C = 3: y = 3x + v
    L3, P3, _ = lqe([[a]], [[1.0]], [[3.0]], [[q]], [[r]])
    p3 = r * (a + np.sqrt(a * a + 9 * q / r)) / 9
    assert P3[0, 0] == pytest.approx(p3, rel=1e-12)
    assert L3[0, 0] == pytest.approx(3 * p3 / r, rel=1e-12)
    Ar = np.diag([-1.0, -2.0])
    with pytest.raises(DesignError, match="lqe: RN must be 1x1"):
        lqe(Ar, np.eye(2), [[1.0, 0.0]], np.eye(2), np.eye(2))
    with pytest.raises(DesignError, match="dlqe: QN must be 2x2"):
        dlqe(0.5 * Ar, np.eye(2), [[1.0, 0.0]], np.eye(1), [[1.0]])
    with pytest.raises(DesignError, match="lqe: NN must be 2x1"):
        lqe(Ar, np.eye(2), [[1.0, 0.0]], np.eye(2), [[1.0]], NN=np.zeros((1, 2)))
    with pytest.raises(DesignError, match="QN must be positive semidefinite"):
        lqe(Ar, np.eye(2), [[1.0, 0.0]], -np.eye(2), [[1.0]])
    with pytest.raises(DesignError, match="dlqe: the estimator is not asymptotically stable|"
                                          "dlqe: the Riccati"):
        dlqe(np.diag([2.0, 0.5]), np.eye(2), [[0.0, 1.0]], np.eye(2), [[1.0]])


def test_place_ackermann_by_hand_and_mimo():
    # double integrator, poles p1, p2: s² + K2 s + K1 = (s − p1)(s − p2)
    K = place(A2, B2, [-2.0, -3.0])
    np.testing.assert_allclose(K, [[6.0, 5.0]], rtol=1e-12)
    K = place(A2, B2, [-1 + 1j, -1 - 1j])
    np.testing.assert_allclose(K, [[2.0, 2.0]], rtol=1e-12)
    assert K.dtype == float and K.shape == (1, 2)
    # third order, companion form: the gain is the coefficient difference (by hand)
    A3 = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -2.0, -3.0]])
    K3 = place(A3, [[0.0], [0.0], [1.0]], [-1.0, -2.0, -4.0])   # s³ + 7s² + 14s + 8
    np.testing.assert_allclose(K3, [[8.0 - 1.0, 14.0 - 2.0, 7.0 - 3.0]], rtol=1e-12)
    with pytest.raises(DesignError, match="not controllable"):
        place(np.diag([-1.0, -2.0]), [[0.0], [1.0]], [-1.0, -3.0])
    # two inputs: scipy's place_poles; the closed loop has the poles asked for
    Bm = np.eye(2)
    Km = place(np.diag([1.0, 2.0]), Bm, [-1.0, -5.0])
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(np.diag([1.0, 2.0]) - Bm @ Km).real),
                               [-5.0, -1.0], rtol=1e-10)


def test_omega_n_from_bandwidth_closed_form_casadi_and_refusals():
    # Fossen's printed form ω_b = ω_n √(1 − 2ζ² + √(4ζ⁴ − 4ζ² + 2)) at moderate ζ
    for zeta in (0.3, 0.7, 1.2):
        wn = omega_n_from_bandwidth(zeta, 0.5)
        assert 0.5 == pytest.approx(wn * np.sqrt(1 - 2 * zeta ** 2 + np.sqrt(
            4 * zeta ** 4 - 4 * zeta ** 2 + 2)), rel=1e-13)
        z, w = ca.SX.sym("z"), ca.SX.sym("w")
        f = ca.Function("f", [z, w], [omega_n_from_bandwidth(z, w)])
        assert float(f(zeta, 0.5)) == pytest.approx(wn, rel=1e-14)
    with pytest.raises(DesignError, match="zeta and omega_b must be > 0"):
        omega_n_from_bandwidth(0.0, 1.0)
    with pytest.raises(DesignError, match="zeta and omega_b must be > 0"):
        omega_n_from_bandwidth(0.7, 0.0)
    f = ca.Function("f", [z], [omega_n_from_bandwidth(z, 0.5)])
    assert float(f(50.0)) == pytest.approx(omega_n_from_bandwidth(50.0, 0.5), rel=1e-12)


def test_bandwidth_of_a_first_order_lag_other_drops_and_refusal():
    """H = a/(s + a): |H(jω)| = a/√(ω² + a²), so |H| = d·|H(0)| at ω = a √(1/d² − 1)."""
    a = 3.0
    assert bandwidth([a], [1.0, a]) == pytest.approx(a, rel=1e-10)
    assert bandwidth([a], [1.0, a], drop=0.5) == pytest.approx(a * np.sqrt(3.0), rel=1e-10)
    assert bandwidth([2 * a], [1.0, a], drop=0.5) == pytest.approx(a * np.sqrt(3.0), rel=1e-10)
    assert bandwidth([a], [1.0, a], w_max=100.0) == pytest.approx(a, rel=1e-10)
    # a slow pole at 1e-3 rad/s: found although far below 1
    assert bandwidth([1e-3], [1.0, 1e-3]) == pytest.approx(1e-3, rel=1e-9)
    # a fast lead-lag (s + 100)/(s + 1000)·10: |H| rises, never falls to 1/√2 of |H(0)|
    with pytest.raises(DesignError, match="never crosses"):
        bandwidth([10.0, 1000.0], [1.0, 1000.0])
    with pytest.raises(DesignError, match="never crosses"):
        bandwidth([a], [1.0, a], w_max=1.0)


def test_bryson_values_names_and_refusals():
    np.testing.assert_array_equal(bryson([2.0, 0.5]), np.diag([0.25, 4.0]))
    np.testing.assert_array_equal(bryson({"y_e": 10.0}), [[0.01]])
    d = Derivation("q")
    bryson([2.0, 0.5], record=d, names=["psi", "r"])
    assert [s.value for s in d.steps] == [0.25, 4.0]
    assert d.steps[1].equation == sp.Eq(sp.Symbol("q_r"), 1 / sp.Symbol("r_max", positive=True) ** 2)
    d2 = Derivation("q")
    bryson([2.0, 0.5], record=d2)
    assert d2.steps[0].equation.lhs == sp.Symbol("q_x1")
    assert d2.steps[1].equation.lhs == sp.Symbol("q_x2")
    for bad in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(DesignError, match="bryson: the largest value of x2 must be > 0"):
            bryson([1.0, bad])
    with pytest.raises(DesignError, match="largest value of delta"):
        bryson({"y_e": 1.0, "delta": 0.0})


def test_match_coefficients_by_hand_and_refusals():
    s, kp, kd, T, K = sp.symbols("s K_p K_d T K", positive=True)
    wn, zeta = sp.symbols("omega_n zeta", positive=True)
    # T s² + (1 + K K_d) s + K K_p = T (s² + 2ζω_n s + ω_n²): not monic on the left
    sol = match_coefficients(T * s ** 2 + (1 + K * kd) * s + K * kp,
                             3 * (s ** 2 + 2 * zeta * wn * s + wn ** 2), [kp, kd], s)
    assert sp.simplify(sol[kp] - T * wn ** 2 / K) == 0
    assert sp.simplify(sol[kd] - (2 * zeta * wn * T - 1) / K) == 0
    with pytest.raises(DesignError, match="degree 2 against 3"):
        match_coefficients(s ** 2 + kp * s + kd, (s + 1) ** 3, [kp, kd], s)
    with pytest.raises(DesignError, match="have 0 solutions"):
        match_coefficients(s ** 2 + kp * s + kp, s ** 2 + 2 * s + 3, [kp], s)
    with pytest.raises(DesignError, match="have 2 solutions"):
        k = sp.Symbol("k")                      # k² = 4: k = ±2
        match_coefficients(s ** 2 + k ** 2 * s + 1, s ** 2 + 4 * s + 1, [k], s)
    d = Derivation("p")
    match_coefficients(2 * s ** 2 + 2 * kd * s + 2 * kp, s ** 2 + 3 * s + 5, [kp, kd], s, record=d)
    assert len(d.steps) == 4
    # a numeric leading coefficient: the step still shows both sides (it was SymPy's `True`)
    assert isinstance(d.steps[0].equation, sp.Equality)
    assert d.steps[0].equation.rhs == s ** 2 + kd * s + kp
    assert d.steps[-1].equation == (sp.Eq(kp, 5), sp.Eq(kd, 3))
    assert d.verify() >= 2


@pytest.mark.parametrize("eps", [1.0, 1e-12])
def test_weight_detectability_does_not_depend_on_the_time_unit(eps):
    """A = ε [[1, 1], [0, 1]] (a Jordan block, eigenvalue ε > 0 twice), Q = diag(1, 0): x₁ sees
    x₂ through the coupling, rank [C; CA/ε] = rank [[1, 0], [1, 1]] = 2 for every ε > 0
    (by hand), so (A, Q) is detectable in any time unit; Q = diag(0, 1) weights only x₂,
    which x₁ does not feed: not detectable."""
    J = eps * np.array([[1.0, 1.0], [0.0, 1.0]])
    assert np.linalg.matrix_rank(np.vstack([[1.0, 0.0], J[0] / eps])) == 2
    assert is_weight_detectable(J, np.diag([1.0, 0.0]))
    assert not is_weight_detectable(J, np.diag([0.0, 1.0]))


def test_dlqe_with_cross_covariance_scalar_by_hand():
    """x⁺ = a x + w, y = x + v, E[w²] = q, E[v²] = r, E[w v] = n: the prior covariance solves
    P = a²P − (aP + n)²/(P + r) + q, i.e. P² + (r − a²r + 2an − q) P + n² − q r = 0 (by hand),
    and L = (aP + n)/(P + r)."""
    a, q, r, n = 2.0, 1.0, 1.0, 0.3
    b, c = r - a * a * r + 2 * a * n - q, n * n - q * r
    p = (-b + np.sqrt(b * b - 4 * c)) / 2
    L, P, E = dlqe([[a]], [[1.0]], [[1.0]], [[q]], [[r]], NN=[[n]])
    assert P[0, 0] == pytest.approx(p, rel=1e-12)
    assert L[0, 0] == pytest.approx((a * p + n) / (p + r), rel=1e-12)
    assert E[0] == pytest.approx(a - (a * p + n) / (p + r), rel=1e-12)
    # the continuous one likewise: 2aP − (P + n)²/r + q = 0, L = (P + n)/r
    L, P, E = lqe([[a]], [[1.0]], [[1.0]], [[q]], [[r]], NN=[[n]])
    pc = (a * r - n) + np.sqrt((a * r - n) ** 2 + q * r - n * n)
    assert P[0, 0] == pytest.approx(pc, rel=1e-12)
    assert L[0, 0] == pytest.approx((pc + n) / r, rel=1e-12)


def test_lqr_refuses_a_riccati_solution_that_does_not_stabilise(monkeypatch):
    """The closed-loop check is the guard against a wrong ARE answer: feed it one. For
    ẋ = 0.5 x + u, S = 0.1 gives K = 0.1 and A − BK = 0.4 > 0 (by hand): refused."""
    import scipy.linalg

    monkeypatch.setattr(scipy.linalg, "solve_continuous_are", lambda *a, **k: np.array([[0.1]]))
    with pytest.raises(DesignError, match=r"lqr: the closed loop is not asymptotically stable "
                                          r"\(max Re λ = 0.4\)"):
        lqr([[0.5]], [[1.0]], [[1.0]], [[1.0]])
    monkeypatch.setattr(scipy.linalg, "solve_discrete_are", lambda *a, **k: np.array([[0.1]]))
    # x⁺ = 2x + u, S = 0.1: K = (0.1 + 1)⁻¹ 0.2, A − BK = 2 − 0.2/1.1 > 1
    with pytest.raises(DesignError, match="dlqr: the closed loop is not asymptotically stable"):
        dlqr([[2.0]], [[1.0]], [[1.0]], [[1.0]])
    with pytest.raises(DesignError, match="dlqe: the estimator is not asymptotically stable"):
        dlqe([[2.0]], [[1.0]], [[1.0]], [[1.0]], [[1.0]])


# -- care and its numpy-only check (round 22: the verified result cache) -------------------------

def _scalar_care(a, b, q, r):
    """Stabilising root of 2aS − b²S²/r + q = 0 (by hand): S = r (a + √(a² + b² q / r)) / b²."""
    return r * (a + np.sqrt(a * a + b * b * q / r)) / (b * b)


def _care_threshold(A, B, Q, R, S, rtol=1e-12):
    """care_solution_ok's documented residual tolerance, typed again in numpy."""
    G = B @ np.linalg.inv(R) @ B.T
    return rtol * (1 + np.abs(A.T @ S).max() + np.abs(S @ G @ S).max() + np.abs(Q).max())


@pytest.mark.parametrize("a, b, q, r", [(1.0, 1.0, 1.0, 1.0), (0.5, 2.0, 10.0, 3.0),
                                        (-2.0, 1.0, 0.1, 0.01), (0.0, 1.0, 4.0, 1.0)])
def test_care_of_a_scalar_system_by_hand_and_its_check_at_the_tolerance(a, b, q, r):
    from gnc_sym.design import care, care_solution_ok

    S0 = _scalar_care(a, b, q, r)
    M = [np.array([[v]]) for v in (a, b, q, r)]
    assert care(*M)[0, 0] == pytest.approx(S0, rel=1e-13)
    assert care_solution_ok(*M, [[S0]])
    # the residual is linear in a small dS: 2 (a − b² S / r) dS; below and above the documented
    # tolerance rtol (1 + |AᵀS| + |SGS| + |Q|)
    slope = abs(2 * (a - b * b * S0 / r))
    thr = _care_threshold(*M, np.array([[S0]]))
    for f, ok in ((0.8, True), (1.25, False)):
        for sgn in (1, -1):
            dS = sgn * f * thr / slope
            assert care_solution_ok(*M, [[S0 + dS]]) is ok, (f, sgn)


def test_care_against_scipy_and_the_check_of_a_three_state_two_input_system():
    from gnc_sym.design import care, care_solution_ok

    A = np.array([[0.0, 1.0, 0.0], [-2.0, -0.3, 1.0], [0.5, 0.0, 0.4]])
    B = np.array([[0.0, 1.0], [1.0, 0.0], [0.2, 1.0]])
    Q = np.diag([3.0, 1.0, 0.5])
    R = np.array([[2.0, 0.3], [0.3, 1.0]])
    want = sla.solve_continuous_are(A, B, Q, R)
    S = care(A, B, Q, R)
    np.testing.assert_allclose(S, want, rtol=1e-12, atol=1e-13)
    assert care_solution_ok(A, B, Q, R, want)
    thr = _care_threshold(A, B, Q, R, want)
    # one entry, symmetrically, off by far below / above what the tolerance allows
    E = np.zeros((3, 3))
    E[0, 2] = E[2, 0] = 1.0
    assert care_solution_ok(A, B, Q, R, want + 1e-3 * thr * E)
    assert not care_solution_ok(A, B, Q, R, want + 1e3 * thr * E)
    assert not care_solution_ok(A, B, Q, R, want * (1 + 1e-9))
    assert not care_solution_ok(A, B, Q, R, want.T @ np.diag([1.0, 1.0, 1.0 + 1e-6]))
    # the solution of another R is not this one's
    assert not care_solution_ok(A, B, Q, 2 * R, want)


def test_care_check_refuses_shapes_nan_asymmetry_indefinite_and_non_stabilising():
    from gnc_sym.design import care_solution_ok

    # A = −I, B = 0: AᵀS + SᵀA = −Q for S = Q/2 + any skew K (exactly), A − GS = −I Hurwitz:
    # only the symmetry rule tells; tolerance 1e-12 (1 + max|S|) = 1.5e-12 here
    A, B, R = -np.eye(2), np.zeros((2, 1)), np.eye(1)
    Q = np.eye(2)
    S0 = 0.5 * Q
    K = np.array([[0.0, 1.0], [-1.0, 0.0]])
    assert care_solution_ok(A, B, Q, R, S0)
    assert care_solution_ok(A, B, Q, R, S0 + 0.6e-12 * K)      # |S − Sᵀ| = 1.2e-12
    assert not care_solution_ok(A, B, Q, R, S0 + 0.9e-12 * K)  # 1.8e-12
    assert not care_solution_ok(A, B, Q, R, S0 + 1e-3 * K)
    # Q indefinite: S = Q/2 solves the equation and stabilises, but is not PSD
    for e, ok in ((1.2e-12, True), (1.8e-12, False), (0.5, False)):
        Qe = np.diag([1.0, -2 * e])
        assert care_solution_ok(A, B, Qe, R, 0.5 * Qe) is ok, e
    # shapes and NaN: False, not an exception
    assert not care_solution_ok(A, B, Q, R, np.eye(3))
    assert not care_solution_ok(A, B, Q, R, np.zeros((2, 1)))
    assert not care_solution_ok(A, B, Q, R, [[0.5, np.nan], [np.nan, 0.5]])
    assert not care_solution_ok(A, B, Q, R, [[0.5, np.inf], [0.0, 0.5]])
    # ẋ = a x + u, q = 0: S = 0 solves 2aS − S² = 0 and is PSD, but A − GS = a is not Hurwitz
    # (the stabilising root is S = 2a); a = 0: S = 0 leaves an integrator on the axis
    one = np.eye(1)
    assert not care_solution_ok(0.3 * one, one, 0 * one, one, [[0.0]])
    assert care_solution_ok(0.3 * one, one, 0 * one, one, [[0.6]])
    assert not care_solution_ok(0 * one, one, 0 * one, one, [[0.0]])
    # double integrator, Q = I, R = 1 (Anderson & Moore 1990 §3.3): the other root is refused
    s3 = np.sqrt(3.0)
    assert care_solution_ok(A2, B2, np.eye(2), one, [[s3, 1.0], [1.0, s3]])
    assert not care_solution_ok(A2, B2, np.eye(2), one, [[-s3, 1.0], [1.0, -s3]])
    # the default rtol is 1e-12: an S off by 1e-11 of itself is refused, by 1e-14 accepted
    S = np.array([[s3, 1.0], [1.0, s3]])
    assert care_solution_ok(A2, B2, np.eye(2), one, S * (1 + 1e-14))
    assert not care_solution_ok(A2, B2, np.eye(2), one, S * (1 + 1e-11))
    assert care_solution_ok(A2, B2, np.eye(2), one, S * (1 + 1e-11), rtol=1e-9)


def test_care_refuses_a_system_without_a_stabilising_solution_and_is_not_cached_by_default(
        result_cache_on):
    from gnc_sym.design import care

    with pytest.raises(DesignError, match="lqr: the Riccati equation has no stabilising solution"):
        care([[1.0]], [[0.0]], [[1.0]], [[1.0]])          # an unstable mode no input reaches
    care(A2, B2, np.eye(2), [[1.0]])
    assert not list((result_cache_on / "results").glob("design.care_*.json"))
    S = care(A2, B2, np.eye(2), [[1.0]], cache=True)
    assert len(list((result_cache_on / "results").glob("design.care_*.json"))) == 1
    np.testing.assert_allclose(S, [[np.sqrt(3), 1.0], [1.0, np.sqrt(3)]], rtol=1e-12)
    K, S2, _ = lqr(A2, B2, np.eye(2), [[1.0]], cache=True)   # lqr's cache= path: the same entry
    assert len(list((result_cache_on / "results").glob("design.care_*.json"))) == 1
    np.testing.assert_allclose(K, [[1.0, np.sqrt(3)]], rtol=1e-12)


def test_care_check_with_rtol_zero_accepts_an_exact_solution():
    """Exact arithmetic cases: ẋ = u, q = 4, r = 1 gives S = 2 (2aS − S² + 4 = 0 at a = 0) with a
    residual of exactly 0; A = −I, B = 0, Q = diag(1, 0) gives S = diag(1/2, 0), exactly
    symmetric and singular PSD. Each rule compares with ``>`` / ``<``: a zero error passes at
    rtol = 0."""
    from gnc_sym.design import care_solution_ok

    one = np.eye(1)
    assert care_solution_ok(0 * one, one, 4 * one, one, [[2.0]], rtol=0.0)
    assert not care_solution_ok(0 * one, one, 4 * one, one, [[2.0 + 2 ** -51]], rtol=0.0)
    Q = np.diag([1.0, 0.0])
    assert care_solution_ok(-np.eye(2), np.zeros((2, 1)), Q, one, 0.5 * Q, rtol=0.0)
    assert care_solution_ok(-np.eye(2), np.zeros((2, 1)), np.eye(2), one, 0.5 * np.eye(2),
                            rtol=0.0)


# -- round 23: the rules' tolerances tried on both sides, the stability guards at the boundary ----

def test_check_poles_too_many_and_the_partner_tolerance_of_a_small_pole():
    """One pole per state, not more; the partner tolerance is 1e-9 · max(1, |z|): absolute
    1e-9 for |z| = 0.22 (0.5e-9 off is a partner, 1.5e-9 is not)."""
    with pytest.raises(ParameterError, match=r"3 poles needed \(one per state\) \(got 4\)"):
        check_poles([-1, -2, -3, -4], 3)
    z = -0.1 + 0.2j
    check_poles([z, np.conj(z) + 0.5e-9j], 2)
    with pytest.raises(ParameterError, match="no conjugate partner"):
        check_poles([z, np.conj(z) + 1.5e-9j], 2)


def test_weight_detectability_at_zero_and_near_the_axis():
    """A = 0 (every mode on the axis): detectable iff Q has full rank (PBH with λI − A = 0);
    a mode within 1e-9 of the axis counts as on it, one at −1.5e-9 as stable (the documented
    rounding allowance, both sides); at rtol = 0 an exactly zero singular value is no rank."""
    assert is_weight_detectable(np.zeros((2, 2)), np.eye(2))
    assert not is_weight_detectable(np.zeros((2, 2)), np.diag([1.0, 0.0]))
    assert not is_weight_detectable(np.diag([-0.5e-9, -1.0]), np.diag([0.0, 1.0]))
    assert is_weight_detectable(np.diag([-1.5e-9, -1.0]), np.diag([0.0, 1.0]))
    # λ = 1: [λI − A; Q] / scales = [[0, 0], [0, 1], [0, 0], [0, 1]], rank 1 exactly
    assert not is_weight_detectable(np.diag([1.0, -1.0]), np.diag([0.0, 1.0]), rtol=0.0)
    assert is_weight_detectable(np.diag([-1.0, 1.0]), np.diag([0.0, 1.0]), rtol=0.0)


def test_weight_rules_tolerances_on_both_sides():
    """Symmetry within 1e-12 · max(1, max|M|), eigenvalues within 1e-12 · max(1, max|λ|):
    tried just inside and just outside, at unit scale and at 0.1 (where the max(1, ·) holds)."""
    ok = lambda Q, R=1.0: lqr(A2, B2, Q, R)  # noqa: E731
    ok([[1.0, 0.5e-12], [0.0, 1.0]])
    with pytest.raises(DesignError, match="Q must be symmetric"):
        ok([[1.0, 1.5e-12], [0.0, 1.0]])
    ok(0.1 * np.array([[1.0, 0.5e-11], [0.0, 1.0]]))          # asymmetry 0.5e-12 at scale 0.1
    ok(np.diag([1.0, -0.5e-12]))
    with pytest.raises(DesignError, match=r"Q must be positive semidefinite \(smallest "
                                          r"eigenvalue -1.5e-12\)"):
        ok(np.diag([1.0, -1.5e-12]))
    ok(np.diag([0.1, -0.5e-12]))                                # max|λ| = 0.1: tolerance 1e-12
    K, _, _ = ok(np.eye(2), 1.5e-12)                           # R above 1e-12: definite
    # double integrator, Q = I, R = r (by hand from the ARE): K = [1/√r, √(1/r + 2/√r)]
    r = 1.5e-12
    np.testing.assert_allclose(K, [[1 / np.sqrt(r), np.sqrt(1 / r + 2 / np.sqrt(r))]], rtol=1e-6)


def test_estimator_weights_must_be_square():
    Ar = np.diag([-1.0, -2.0])
    for QN in ([[1.0, 0.0]], [[1.0], [0.0]]):
        with pytest.raises(DesignError, match=r"QN must be square, got shape"):
            lqe(Ar, np.eye(2), [[1.0, 0.0]], QN, [[1.0]])


def test_discrete_designs_refuse_a_closed_loop_on_the_unit_circle():
    """x⁺ = x + u with q = 0: S = 0, K = 0, E = 1 exactly (by hand): not asymptotically stable.
    The estimator x⁺ = x, y = x + v with no process noise likewise: P = 0, L = 0, E = 1."""
    with pytest.raises(DesignError, match=r"dlqr: the closed loop is not asymptotically stable "
                                          r"\(max \|λ\| = 1\)"):
        dlqr([[1.0]], [[1.0]], [[0.0]], [[1.0]])
    with pytest.raises(DesignError, match=r"dlqe: the estimator is not asymptotically stable "
                                          r"\(max \|λ\| = 1\)"):
        dlqe([[1.0]], [[0.0]], [[1.0]], [[1.0]], [[1.0]])
    # x⁺ = 2x, no input: no stabilising solution at all (scipy's failure, as a DesignError)
    with pytest.raises(DesignError, match="dlqr: the Riccati equation has no stabilising solution"):
        dlqr([[2.0]], [[0.0]], [[1.0]], [[1.0]])


def test_lqr_refuses_a_closed_loop_on_the_axis(monkeypatch):
    """ẋ = 0.5 x + u with S = 0.5 (not the stabilising root 0.5 + √1.25): K = 0.5 and
    A − BK = 0 exactly (by hand), on the imaginary axis: refused."""
    import scipy.linalg

    monkeypatch.setattr(scipy.linalg, "solve_continuous_are", lambda *a, **k: np.array([[0.5]]))
    with pytest.raises(DesignError, match=r"lqr: the closed loop is not asymptotically stable "
                                          r"\(max Re λ = 0\)"):
        lqr([[0.5]], [[1.0]], [[1.0]], [[1.0]])


def test_riccati_failures_are_design_errors(monkeypatch):
    """scipy's LinAlgError / ValueError from the Riccati solvers become one-line DesignErrors
    naming the design, and a failed SDP (no value) a DesignError of lqr_lmi."""
    import cvxpy
    import scipy.linalg

    for exc in (np.linalg.LinAlgError("singular"), ValueError("bad")):
        def boom(*a, _e=exc, **k):
            raise _e
        monkeypatch.setattr(scipy.linalg, "solve_continuous_are", boom)
        with pytest.raises(DesignError, match=r"lqe: the Riccati equation has no stabilising "
                                              r"solution \((singular|bad)\)"):
            lqe([[-1.0]], [[1.0]], [[1.0]], [[1.0]], [[1.0]])
        monkeypatch.setattr(scipy.linalg, "solve_discrete_are", boom)
        with pytest.raises(DesignError, match="dlqr: the Riccati equation has no stabilising"):
            dlqr([[0.5]], [[1.0]], [[1.0]], [[1.0]])
    monkeypatch.setattr(cvxpy.Problem, "solve", lambda self, *a, **k: None)
    with pytest.raises(DesignError, match=r"lqr_lmi: the SDP failed"):
        lqr_lmi(A2, B2, np.eye(2), [[1.0]])


def test_match_coefficients_records_only_the_lower_coefficients():
    """Monic polynomials: the leading coefficients are 1 = 1 and are not an equation; the record's
    third step holds exactly the equations of s¹ and s⁰."""
    s, kp, kd = sp.symbols("s K_p K_d")
    d = Derivation("p")
    match_coefficients(s ** 2 + kd * s + kp, s ** 2 + 3 * s + 5, [kp, kd], s, record=d)
    assert d.steps[2].equation == (sp.Eq(kd, 3), sp.Eq(kp, 5))


def test_bandwidth_of_a_polynomial_sees_its_zeros():
    """H(s) = s² + 2ζω₀s + ω₀² (zeros, no poles; ζ = 0.05, ω₀ = 1e5 rad/s): with x = ω²/ω₀²,
    |H(jω)|² = ω₀⁴((1 − x)² + 4ζ²x) = ω₀⁴/2 at x = a − √(a² − 1/2), a = 1 − 2ζ² (by hand), past
    1e4 rad/s: the search must reach past the zeros of H when its denominator is a constant
    (it stopped at 1e4 and reported no crossing)."""
    w0, z = 1e5, 0.05
    a = 1 - 2 * z * z
    want = w0 * np.sqrt(a - np.sqrt(a * a - 0.5))
    assert bandwidth([1.0, 2 * z * w0, w0 ** 2], [1.0]) == pytest.approx(want, rel=1e-10)
    assert bandwidth([1.0, 2 * z * w0, w0 ** 2], [2.0]) == pytest.approx(want, rel=1e-10)


def test_lqe_refuses_an_estimator_on_the_axis():
    """An undamped oscillator ẋ₁ = x₂, ẋ₂ = −x₁ with no process noise (G = 0), y = x₁: P = 0
    solves the filter Riccati equation, L = 0 and E = ±j (by hand): no stabilising solution
    exists ((A, G) is not stabilisable), so lqe refuses, as dlqe and lqr do."""
    with pytest.raises(DesignError, match=r"lqe: the estimator is not asymptotically stable "
                                          r"\(max Re λ = 0\)"):
        lqe([[0.0, 1.0], [-1.0, 0.0]], [[0.0], [0.0]], [[1.0, 0.0]], [[1.0]], [[1.0]])
    with pytest.raises(DesignError, match="lqe: the estimator is not asymptotically stable"):
        lqe([[0.0]], [[0.0]], [[1.0]], [[1.0]], [[1.0]])
