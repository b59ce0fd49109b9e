"""Mutation-driven tests of gnc_sym/lyapunov.py (issue 24): decay rates worked by hand, the
refusals by their rule, and the solver's failure turned into a DesignError."""
import numpy as np
import pytest

import gnc_sym.lyapunov as lyap
from gnc_sym.errors import DesignError
from gnc_sym.lyapunov import lyapunov_certificate, verify


def test_a_marginally_stable_matrix_is_not_hurwitz():
    # an integrator (eigenvalue exactly 0) has the certificate P = I at rate 0, but no decay
    # rate > 0: refused as not Hurwitz, not returned with rate 0
    with pytest.raises(DesignError, match="not Hurwitz"):
        lyapunov_certificate(np.diag([0.0, -1.0]))
    with pytest.raises(DesignError, match="not Hurwitz"):
        lyapunov_certificate([np.diag([-1.0, -2.0]), np.array([[0.0, 1.0], [-1.0, 0.0]])])


def test_rate_given_is_kept_in_the_units_of_A():
    # scale 100 (the largest entry): the rate is certified and reported in 1/s, not scaled
    A = np.diag([-100.0, -30.0])
    c = lyapunov_certificate(A, rate=20.0)
    assert c.rate == 20.0 and c.verified
    assert np.linalg.eigvalsh(A.T @ c.P + c.P @ A + 40.0 * c.P).max() <= 1e-7 * np.abs(c.P).max()
    assert c.as_dict() == {"P": c.P.tolist(), "decay_rate": 20.0, "verified": True}
    with pytest.raises(DesignError, match="no P > 0 certifies decay rate 31"):
        lyapunov_certificate(A, rate=31.0)
    # bisection on a large matrix: the rate is the spectral abscissa 30 (a diagonal A), in 1/s
    assert lyapunov_certificate(A).rate == pytest.approx(30.0, rel=1e-3)


def test_bisection_rate_of_a_family_is_the_worst_member():
    # diagonal members share P = I: the common rate is the slowest decay, 0.5
    c = lyapunov_certificate([np.diag([-1.0, -2.0]), np.diag([-0.5, -3.0])])
    assert c.rate == pytest.approx(0.5, rel=1e-3) and c.rate < 0.5
    margin, pd = verify(c.P, [np.diag([-1.0, -2.0]), np.diag([-0.5, -3.0])], c.rate)
    assert pd and margin <= 1e-7 and c.margin == pytest.approx(margin, abs=1e-12)


def test_verify_by_hand():
    # P = I, A = −I, rate 0.25: AᵀP + PA + 2λP = (−2 + 0.5) I, λ_min(P) = 1
    m, pd = verify(np.eye(2), [-np.eye(2)], 0.25)
    assert m == pytest.approx(-1.5) and pd
    # P = 2I: worst eigenvalue −3, divided by λ_min(P) = 2
    m, pd = verify(2 * np.eye(2), [-np.eye(2)], 0.25)
    assert m == pytest.approx(-1.5)
    # the worst member of the family counts: −0.5 I gives −1 + 0.5
    m, _ = verify(np.eye(2), [-np.eye(2), -0.5 * np.eye(2)], 0.25)
    assert m == pytest.approx(-0.5)


def test_a_solver_error_is_a_design_error(monkeypatch):
    import cvxpy as cp

    def boom(self, *a, **k):
        raise cp.error.SolverError("Clarabel failed")

    monkeypatch.setattr(cp.Problem, "solve", boom)
    with pytest.raises(DesignError, match="no P > 0 certifies decay rate 0.1"):
        lyapunov_certificate(np.diag([-1.0, -2.0]), rate=0.1)
    with pytest.raises(DesignError, match="no common quadratic Lyapunov function"):
        lyapunov_certificate(np.diag([-1.0, -2.0]))


def test_verify_of_an_indefinite_P_reports_a_violation():
    # P = diag(1, −0.5), A = −I, rate 0.1: AᵀP + PA + 0.2 P = −1.8 P = diag(−1.8, 0.9); the worst
    # eigenvalue 0.9 > 0 must stay positive whatever λ_min(P) < 0 is (it is not divided by −0.5)
    m, pd = verify(np.diag([1.0, -0.5]), [-np.eye(2)], 0.1)
    assert m > 0 and not pd


def test_a_small_positive_slack_is_refused(monkeypatch):
    # A = [[−1, 2], [0, −1]], P = I: AᵀP + PA + 0.2 I has eigenvalues 0.2 and −3.8 (by hand):
    # slack 0.2, far above the tolerance 1e-7
    A = np.array([[-1.0, 2.0], [0.0, -1.0]])
    assert np.linalg.eigvalsh(A.T + A + 0.2 * np.eye(2)).max() == pytest.approx(0.2)
    monkeypatch.setattr(lyap, "_solve", lambda As, rate, solver: np.eye(2))
    with pytest.raises(DesignError, match=r"does not verify \(slack 0.2\)"):
        lyapunov_certificate(A, rate=0.1)
    # an explicit looser tol accepts it: the slack is reported as the margin
    c = lyapunov_certificate(A, rate=0.1, tol=0.5)
    assert c.margin == pytest.approx(0.2) and c.verified
