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


# -- the second sample's survivors (seed 1) ------------------------------------------------------

def test_the_certified_rate_is_backed_off_from_the_largest_one():
    """A = −I: every λ ≤ 1 is certified by P = I (AᵀP + PA + 2λP = 2(λ − 1)I), none above, so the
    bisection converges to 1 to within 1e-6 and the rate is backed off by 1e-4 below it."""
    c = lyapunov_certificate(-np.eye(2))
    assert 0.9999 * (1 - 2e-6) <= c.rate <= 0.9999 * (1 + 1e-9)
    assert np.allclose(c.P, np.eye(2), atol=1e-6)


@pytest.mark.parametrize("a", [1e-3, 1e-5])
def test_a_slow_member_is_resolved_to_the_bisections_relative_precision(a):
    """diag(−a, −1): the largest rate is the slow eigenvalue's a (P diagonal); found to 1e-6 of
    itself (relative to the rate, not to the family's scale of 1: the bisection starts from
    [0, a], and 30 halvings of a wider bracket would leave 1e-9 absolute) and backed off."""
    c = lyapunov_certificate(np.diag([-a, -1.0]))
    assert a * 0.9999 * (1 - 2e-6) <= c.rate <= a * 0.9999 * (1 + 1e-6)


def test_the_trace_minimal_p_at_a_given_rate_matches_an_independent_solve():
    """For a non-normal A at λ = 0.5, P is the trace-minimal solution of P ⪰ I,
    AᵀP + PA + 2λP ⪯ 0 (normalised to λ_min(P) = 1): the same SDP solved by SCS (another
    algorithm, first-order splitting) in the test."""
    import cvxpy as cp

    A, lam = np.array([[-1.0, 3.0], [0.0, -2.0]]), 0.5
    P = cp.Variable((2, 2), symmetric=True)
    M = A.T @ P + P @ A + 2 * lam * P
    cp.Problem(cp.Minimize(cp.trace(P)), [P >> np.eye(2), 0.5 * (M + M.T) << 0]).solve(
        solver="SCS", eps=1e-10, max_iters=200000)
    ref = P.value / np.linalg.eigvalsh(P.value).min()
    assert lyapunov_certificate(A, rate=lam).P == pytest.approx(ref, rel=2e-4, abs=2e-4)


def test_a_family_of_large_entries_is_scaled_before_the_solve():
    """1e8·A with A = [[−1, 3], [0, −2]]: the certified rate scales with A, 1e8 times that of A
    (whose largest rate is its slowest eigenvalue's 1, backed off by 1e-4); at entries of 1e8 the
    SDP finds it only on the matrices divided by their largest entry."""
    A = np.array([[-1.0, 3.0], [0.0, -2.0]])
    small = lyapunov_certificate(A).rate
    big = lyapunov_certificate(1e8 * A)
    assert big.rate == pytest.approx(1e8 * small, rel=1e-6)
    assert 0.9999 * (1 - 2e-6) <= small <= 0.9999


def test_the_zero_matrix_with_a_rate_is_a_design_error_not_a_division():
    with pytest.raises(DesignError, match="no P > 0 certifies decay rate 0.1"):
        lyapunov_certificate(np.zeros((2, 2)), rate=0.1)


# -- the whole-module run's survivors -------------------------------------------------------------

def test_a_hurwitz_pair_without_a_common_quadratic_lyapunov_function_is_refused_as_such():
    """A1 = [[−1, a], [0, −1]], A2 = A1ᵀ, each Hurwitz. For 2 × 2 matrices a common quadratic
    Lyapunov function exists iff A1 A2 and A1 A2⁻¹ have no negative real eigenvalue (Shorten &
    Narendra, 2003). By hand A1 A2⁻¹ = [[1 − a², −a], [a, 1]]: trace 2 − a², determinant 1, so
    for a = 10 both eigenvalues are real and negative (−49 ± √2400): refused at the feasibility
    test (rate 0); for a = 1.5 (trace −0.25, complex pair) a certificate exists."""
    def pair(a):
        A1 = np.array([[-1.0, a], [0.0, -1.0]])
        return [A1, A1.T]

    A1, A2 = pair(10.0)
    ev = np.linalg.eigvals(A1 @ np.linalg.inv(A2))
    assert np.allclose(np.sort(ev.real), [-49 - np.sqrt(2400), -49 + np.sqrt(2400)])
    assert np.allclose(ev.imag, 0)
    with pytest.raises(DesignError, match="no common quadratic Lyapunov function exists"):
        lyapunov_certificate(pair(10.0))
    c = lyapunov_certificate(pair(1.5))
    assert c.rate > 0
    for A in pair(1.5):
        assert np.linalg.eigvalsh(A.T @ c.P + c.P @ A + 2 * c.rate * c.P).max() <= 1e-7 * np.abs(
            c.P).max()


def test_a_cached_certificate_is_used_only_if_it_verifies_again_with_the_same_slack(monkeypatch):
    """The check handed to the result cache (a loaded entry is used only when it passes), given
    entries worked by hand for A = −I: P = I at λ = 0.25 has the slack −2 + 0.5 = −1.5 (kept);
    the same P with a slack recorded as −1.6 or −1.4 (not bit for bit) and P = I at λ = 2 (slack
    −2 + 4 = +2: positive definite but not a certificate) are refused."""
    import gnc_sym.resultcache as rc

    seen = {}

    def fake(kind, inputs, compute, check=None):
        seen["check"] = check
        return np.eye(2), 0.25, -1.5

    monkeypatch.setattr(rc, "cached", fake)
    c = lyapunov_certificate(-np.eye(2))
    assert (c.rate, c.margin) == (0.25, -1.5)
    check = seen["check"]
    assert check((np.eye(2), 0.25, -1.5))
    assert not check((np.eye(2), 0.25, -1.6))
    assert not check((np.eye(2), 0.25, -1.4))
    assert not check((np.eye(2), 2.0, 2.0))
    # P = diag(1, −0.5) is not positive definite: refused even with its own slack recorded
    bad = np.diag([1.0, -0.5])
    assert not check((bad, 0.25, float(verify(bad, [-np.eye(2)], 0.25)[0])))


def test_a_slack_equal_to_tol_is_accepted_and_one_ulp_above_refused(monkeypatch):
    """The rule is slack <= tol (inclusive): A = [[−1, 2], [0, −1]] with P = I at λ = 0.1 has
    the slack 0.2 (eigenvalues of AᵀP + PA + 0.2 P: 0.2 and −3.8, by hand); tol set to numpy's
    value of that slack is accepted, the next float below it refused."""
    A = np.array([[-1.0, 2.0], [0.0, -1.0]])
    slack = float(np.linalg.eigvalsh(A.T + A + 0.2 * np.eye(2)).max())
    assert slack == pytest.approx(0.2, rel=1e-12)
    monkeypatch.setattr(lyap, "_solve", lambda As, rate, solver: np.eye(2))
    assert lyapunov_certificate(A, rate=0.1, tol=slack).margin == slack
    with pytest.raises(DesignError, match="does not verify"):
        lyapunov_certificate(A, rate=0.1, tol=np.nextafter(slack, 0.0))


def test_the_bisection_stops_at_the_first_relative_width_below_1e6():
    """A = −I: every mid of [0, 1] is certifiable (P = I, 2(λ − 1) I ⪯ 0), so lo = 1 − 2⁻ⁿ and
    hi = 1 after n halvings; the first n with 2⁻ⁿ < 1e-6 is 20, so the rate is
    (1 − 2⁻²⁰)(1 − 1e-4) by hand (30 halvings would give 1 − 2⁻³⁰)."""
    c = lyapunov_certificate(-np.eye(2))
    assert c.rate == pytest.approx((1 - 2.0 ** -20) * (1 - 1e-4), rel=1e-13)


def test_verify_scales_the_slack_by_lambda_min_and_calls_a_singular_P_not_definite():
    """By hand, A = -I, λ = 1/4: AᵀP + PA + 2λP = -1.5 P. For P = I/2 the largest eigenvalue is
    -0.75 and λ_min(P) = 1/2, so the slack is -1.5 (scaled by λ_min, not by 1); P = diag(1, 0)
    has λ_min = 0: not positive definite."""
    A = -np.eye(2)
    slack, pd = verify(0.5 * np.eye(2), [A], 0.25)
    assert slack == pytest.approx(-1.5, rel=1e-14) and pd
    slack, pd = verify(np.diag([1.0, 0.0]), [A], 0.1)
    assert not pd


def test_a_solver_stopped_at_its_iteration_limit_is_no_certificate(monkeypatch):
    """cvxpy fills the variables' values for the status "user_limit" too (a solver stopped by its
    iteration limit); such a P is not the SDP's solution and must not be taken as one."""
    import cvxpy as cp

    solve = cp.Problem.solve

    def stopped(self, *a, **k):
        out = solve(self, *a, **k)
        self._status = "user_limit"
        return out

    monkeypatch.setattr(cp.Problem, "solve", stopped)
    with pytest.raises(DesignError):
        lyapunov_certificate(-np.eye(2), rate=0.5)


@pytest.mark.parametrize("A", [np.zeros((2, 3)), [-np.eye(2), -np.eye(3)], [], np.zeros((0, 0)),
                               [-np.eye(2), np.ones((1, 2, 2))]])
def test_a_family_of_matrices_that_are_not_square_of_one_size_is_refused_by_name(A):
    from gnc_sym.errors import ParameterError

    with pytest.raises(ParameterError, match="parameter 'A': must be a square matrix, or a list"):
        lyapunov_certificate(A)


def test_a_matrix_with_a_non_finite_entry_is_refused_by_name():
    from gnc_sym.errors import ParameterError

    with pytest.raises(ParameterError, match="parameter 'A': entries must be finite numbers"):
        lyapunov_certificate(np.array([[-1.0, np.nan], [0.0, -1.0]]))
