"""python-control (and scipy quadrature) as a second opinion on gnc_sym's linear design tools.

Random seeded systems, 2-6 states and 1-3 inputs: lqr (K, S, E), place, c2d (ZOH and Van Loan's
noise matrix), the steady-state discrete Kalman gain of gnc_sym's filter against control.dlqe, and
controllability/observability ranks. Then the cases where gnc_sym refuses and python-control does
not (or the other way round), asserted as intended.
"""
import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import quad_vec

from gnc_sym import estimation as est
from gnc_sym.design import lqr, place
from gnc_sym.errors import DesignError
from gnc_sym.linear import StateSpace, c2d, ctrb, is_stabilisable, obsv

control = pytest.importorskip("control")

SEEDS = range(8)


def _system(seed):
    rng = np.random.default_rng(1000 + seed)
    n, m = int(rng.integers(2, 7)), int(rng.integers(1, 4))
    A = rng.normal(size=(n, n))
    B = rng.normal(size=(n, m))
    return rng, A, B


def _sorted(ev):
    ev = np.asarray(ev, complex).ravel()
    return ev[np.lexsort((np.round(ev.imag, 8), np.round(ev.real, 8)))]


@pytest.mark.parametrize("seed", SEEDS)
def test_lqr_against_python_control(seed):
    rng, A, B = _system(seed)
    n, m = B.shape
    M = rng.normal(size=(n, n))
    Q = M @ M.T + 0.1 * np.eye(n)
    N = rng.normal(size=(m, m))
    R = N @ N.T + 0.5 * np.eye(m)
    K, S, E = lqr(A, B, Q, R)
    Kc, Sc, Ec = control.lqr(A, B, Q, R)
    scale = np.abs(Sc).max()
    np.testing.assert_allclose(S, Sc, rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(K, Kc, rtol=0, atol=1e-8 * np.abs(Kc).max())
    np.testing.assert_allclose(_sorted(E), _sorted(Ec), rtol=0, atol=1e-7 * np.abs(Ec).max())
    assert np.all(np.real(E) < 0)


@pytest.mark.parametrize("seed", SEEDS)
def test_place_against_python_control(seed):
    rng, A, B = _system(seed)
    n, m = B.shape
    # distinct poles: a complex pair when there is room, the rest real, all in the left half plane
    poles = list(-rng.uniform(0.5, 4.0, n))
    if n >= 3:
        re, im = -rng.uniform(0.5, 2.0), rng.uniform(0.3, 1.5)
        poles[:2] = [re + 1j * im, re - 1j * im]
    K = place(A, B, poles)
    Kc = control.place(A, B, poles)
    assert K.shape == Kc.shape == (m, n)
    want = _sorted(poles)
    np.testing.assert_allclose(_sorted(np.linalg.eigvals(A - B @ K)), want, atol=1e-6)
    np.testing.assert_allclose(_sorted(np.linalg.eigvals(A - B @ Kc)), want, atol=1e-6)
    if m == 1:  # a single input: the gain is unique (Ackermann here, Kautz-Nichols there)
        np.testing.assert_allclose(K, Kc, rtol=1e-6, atol=1e-8 * np.abs(Kc).max())


@pytest.mark.parametrize("seed", SEEDS)
def test_c2d_against_python_control_and_van_loan_against_quadrature(seed):
    rng, A, B = _system(seed)
    n, m = B.shape
    A = A - (np.linalg.eigvals(A).real.max() + 0.2) * np.eye(n)  # any A works; keep it tame
    h = float(rng.uniform(0.05, 0.5))
    C = rng.normal(size=(2, n))
    d = c2d(StateSpace(A, B, C), h)
    dc = control.c2d(control.ss(A, B, C, np.zeros((2, m))), h, method="zoh")
    np.testing.assert_allclose(d.A, dc.A, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(d.B, dc.B, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(d.C, dc.C)
    assert d.dt == dc.dt == h
    # Van Loan's Q_d = ∫₀ʰ e^{As} G Qc Gᵀ e^{Aᵀs} ds against adaptive quadrature of the integrand
    q = int(rng.integers(1, n + 1))
    G = rng.normal(size=(n, q))
    W = rng.normal(size=(q, q))
    Qc = W @ W.T + 0.1 * np.eye(q)
    _, Qd = c2d(StateSpace(A, B), h, Qc=Qc, G=G)
    ref, err = quad_vec(lambda s: sla.expm(A * s) @ G @ Qc @ G.T @ sla.expm(A.T * s), 0.0, h,
                        epsabs=1e-14, epsrel=1e-12)
    np.testing.assert_allclose(Qd, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize("update", ["joseph", "ud"])
@pytest.mark.parametrize("seed", SEEDS)
def test_steady_state_kalman_gain_against_dlqe(seed, update):
    """Iterate the filter's own covariance recursion to its fixed point: the a-priori P is the
    DARE solution of control.dlqe, and Φ K (K = P Hᵀ (H P Hᵀ + R)⁻¹) its predictor gain L."""
    rng = np.random.default_rng(2000 + seed)
    n, p = int(rng.integers(2, 7)), int(rng.integers(1, 4))
    A = rng.normal(size=(n, n))
    Phi = A / (np.abs(np.linalg.eigvals(A)).max() / rng.uniform(0.5, 0.95))  # stable
    H = rng.normal(size=(p, n))
    G = rng.normal(size=(n, n))
    Qd = 0.1 * G @ G.T + 0.01 * np.eye(n)
    r = rng.uniform(0.1, 1.0, p)
    kf = est.discrete_kalman_filter(Phi, np.zeros((n, 1)), H, Qd, r, update=update)
    run = kf.cov_step.fold(400)
    P = np.array(run(np.eye(n), np.zeros(0), np.ones(p)))
    P = np.array(kf.cov_step(P, np.zeros(0), np.ones(p)))   # one more step: a fixed point
    L, Pc, Ec = control.dlqe(Phi, np.eye(n), H, Qd, np.diag(r))
    scale = np.abs(Pc).max()
    np.testing.assert_allclose(P, Pc, rtol=0, atol=1e-9 * scale)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + np.diag(r))
    np.testing.assert_allclose(Phi @ K, L, rtol=0, atol=1e-8 * np.abs(L).max())
    np.testing.assert_allclose(_sorted(np.linalg.eigvals(Phi - Phi @ K @ H)), _sorted(Ec),
                               atol=1e-8)


@pytest.mark.parametrize("seed", SEEDS)
def test_controllability_and_observability_ranks(seed):
    """A = T blkdiag(A1, A2) T⁻¹, B = T [B1; 0], C = [C1, 0] T⁻¹: the ranks are n1 by
    construction (Kalman decomposition); gnc_sym, python-control and the construction agree."""
    rng = np.random.default_rng(3000 + seed)
    n = int(rng.integers(2, 7))
    n1 = int(rng.integers(1, n))
    m = int(rng.integers(1, 4))
    A1, A2 = rng.normal(size=(n1, n1)), rng.normal(size=(n - n1, n - n1))
    T = rng.normal(size=(n, n)) + n * np.eye(n)
    Ti = np.linalg.inv(T)
    A = T @ sla.block_diag(A1, A2) @ Ti
    B = T @ np.vstack([rng.normal(size=(n1, m)), np.zeros((n - n1, m))])
    C = np.hstack([rng.normal(size=(m, n1)), np.zeros((m, n - n1))]) @ Ti
    s = StateSpace(A, B, C)
    tol = 1e-8 * max(1.0, np.abs(ctrb(A, B)).max())
    rk = np.linalg.matrix_rank(ctrb(A, B), tol=tol)
    assert rk == np.linalg.matrix_rank(control.ctrb(A, B), tol=tol) == n1
    np.testing.assert_allclose(ctrb(A, B), control.ctrb(A, B), rtol=1e-12, atol=1e-12 * tol)
    np.testing.assert_allclose(obsv(A, C), control.obsv(A, C), rtol=1e-12, atol=1e-12 * tol)
    assert not s.is_controllable() and not s.is_observable()
    # stabilisable exactly when the unreachable block A2 is Hurwitz
    assert is_stabilisable(A, B) == bool(np.all(np.linalg.eigvals(A2).real < 0))
    full = StateSpace(A1, rng.normal(size=(n1, m)), rng.normal(size=(m, n1)))
    assert full.is_controllable() and full.is_observable()


# ---------------------------------------------------------------------------------------------
# Where the two disagree, on purpose
# ---------------------------------------------------------------------------------------------

def test_lqr_refuses_an_unweighted_integrator_python_control_returns_a_non_stabilising_gain():
    """ẋ = u, Q = 0: the ARE's only solution is S = 0, K = 0, a closed-loop pole at 0.
    python-control returns it; gnc_sym refuses ((A, Q) not detectable), as intended."""
    A, B, Q, R = [[0.0]], [[1.0]], [[0.0]], [[1.0]]
    K, S, E = control.lqr(A, B, Q, R)
    assert np.all(np.real(E) >= 0)           # not a stabilising design
    with pytest.raises(DesignError, match="not detectable"):
        lqr(A, B, Q, R)


def test_lqr_refuses_an_unweighted_unstable_mode_python_control_designs_it():
    """A = diag(1, −1), Q = diag(0, 1): the cost does not see the unstable mode. python-control's
    gain stabilises it anyway (pole mirrored to −1·√2 by the cheapest-control solution); gnc_sym
    refuses, because Q then does not decide the design of that mode (weight it instead)."""
    A, B = np.diag([1.0, -1.0]), np.array([[1.0], [1.0]])
    Q, R = np.diag([0.0, 1.0]), np.array([[1.0]])
    K, S, E = control.lqr(A, B, Q, R)
    assert np.all(np.real(E) < 0)
    with pytest.raises(DesignError, match="not detectable"):
        lqr(A, B, Q, R)
    # weighting the mode a little is accepted, and then the two agree
    Q2 = np.diag([1e-6, 1.0])
    np.testing.assert_allclose(lqr(A, B, Q2, R)[0], control.lqr(A, B, Q2, R)[0], rtol=1e-8)


def test_place_repeated_single_input_poles_gnc_sym_places_them_python_control_refuses():
    """Double integrator, both poles at −2: s² + k2 s + k1 = (s + 2)² gives K = [4, 4] by hand.
    scipy/python-control refuse a pole repeated more often than rank B; Ackermann does not."""
    A, B = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])
    with pytest.raises(ValueError, match="repeated"):
        control.place(A, B, [-2.0, -2.0])
    np.testing.assert_allclose(place(A, B, [-2.0, -2.0]), [[4.0, 4.0]], atol=1e-12)


def test_both_refuse_an_uncontrollable_placement():
    A, B = np.diag([-1.0, -2.0]), np.array([[1.0], [0.0]])
    with pytest.raises(ValueError):
        control.place(A, B, [-3.0, -4.0])
    with pytest.raises(DesignError, match="not controllable"):
        place(A, B, [-3.0, -4.0])
