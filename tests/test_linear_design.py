"""Linear systems and design against scipy and hand closed forms."""
import numpy as np
import pytest
import scipy.linalg as sla

from gnc_sym.design import bandwidth, lqr, lqr_lmi, omega_n_from_bandwidth, place
from gnc_sym.errors import DesignError
from gnc_sym.linear import StateSpace, augment_integral, c2d, is_detectable, is_stabilisable
from gnc_sym.lyapunov import lyapunov_certificate, verify

rng = np.random.default_rng(7)
A3 = np.array([[0, 10, 0], [0, 0, 1], [0, 0, -1 / 22]])
B3 = np.array([[0], [0], [0.1 / 22]])


def test_pbh():
    assert is_stabilisable(A3, B3)
    assert not is_stabilisable(np.diag([1.0, -1.0]), np.array([[0.0], [1.0]]))
    assert is_stabilisable(np.diag([-1.0, 2.0]), np.array([[0.0], [1.0]]))
    assert not is_detectable(np.diag([0.0, -1.0]), np.array([[0.0, 1.0]]))


@pytest.mark.parametrize("seed", range(5))
def test_lqr_equals_scipy_and_lmi(seed):
    r = np.random.default_rng(seed)
    A = r.normal(size=(4, 4))
    B = r.normal(size=(4, 2))
    Q = np.diag(r.uniform(0.5, 2, 4))
    R = np.diag(r.uniform(0.5, 2, 2))
    K, S, E = lqr(A, B, Q, R)
    S_ref = sla.solve_continuous_are(A, B, Q, R)
    np.testing.assert_allclose(S, S_ref, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(K, np.linalg.solve(R, B.T @ S_ref), rtol=1e-9, atol=1e-9)
    assert np.all(E.real < 0)
    K2, S2, _ = lqr_lmi(A, B, Q, R)
    np.testing.assert_allclose(S2, S_ref, rtol=1e-6, atol=1e-6 * np.abs(S_ref).max())


def test_lqr_double_integrator_closed_form():
    # ẍ = u, Q = diag(1, 0), R = 1: K = [1, √2] (hand-worked ARE)
    K, S, E = lqr([[0, 1], [0, 0]], [[0], [1]], np.diag([1.0, 0.0]), 1.0)
    np.testing.assert_allclose(K, [[1, np.sqrt(2)]], atol=1e-12)
    np.testing.assert_allclose(sorted(E, key=np.imag), [(-1 - 1j) / np.sqrt(2), (-1 + 1j) / np.sqrt(2)], atol=1e-12)


def test_lqr_refusals():
    with pytest.raises(DesignError, match="not stabilisable"):
        lqr(np.diag([1.0, -1.0]), [[0.0], [1.0]], np.eye(2), 1)
    Aa = augment_integral(StateSpace(A3, B3, [[1, 0, 0]], output_names=["y_e"]), "y_e")
    with pytest.raises(DesignError, match="not detectable"):
        lqr(Aa.A, Aa.B, np.diag([0, 1, 0, 0]), 1)
    with pytest.raises(DesignError, match="positive semidefinite"):
        lqr(A3, B3, np.diag([1, -1, 0]), 1)
    with pytest.raises(DesignError, match="positive definite"):
        lqr(A3, B3, np.eye(3), 0.0)


def test_augment_integral_shape_and_blocks():
    sys = StateSpace(A3, B3, [[1, 0, 0]], state_names=["y_e", "psi", "r"], output_names=["y_e"])
    a = augment_integral(sys, "y_e")
    assert a.state_names == ["int_y_e", "y_e", "psi", "r"]   # the default name: int_<output>
    assert a.B.shape == (4, 1)
    np.testing.assert_array_equal(a.A[0], [0, 1, 0, 0])
    np.testing.assert_array_equal(a.A[1:, 1:], A3)
    K, S, E = lqr(a.A, a.B, np.diag([1e-4, 1, 0, 0]), 1)
    assert np.all(E.real < 0)


def test_c2d_van_loan_with_G_against_quadrature():
    # Q_d = ∫₀ʰ e^{As} G Qc Gᵀ e^{Aᵀs} ds by Gauss-Legendre quadrature (independent of Van Loan)
    A = np.array([[0.0, 1.0], [-2.0, -0.3]])
    G = np.array([[0.0], [1.5]])
    Qc, h = np.array([[0.7]]), 0.4
    _, Qd = c2d(StateSpace(A, np.zeros((2, 1))), h, Qc=Qc, G=G)
    s, w = np.polynomial.legendre.leggauss(30)
    s, w = 0.5 * h * (s + 1), 0.5 * h * w
    ref = sum(wi * sla.expm(A * si) @ G @ Qc @ G.T @ sla.expm(A.T * si) for si, wi in zip(s, w))
    np.testing.assert_allclose(Qd, ref, rtol=1e-10, atol=1e-14)


def test_c2d_zoh_and_van_loan_against_closed_form():
    # scalar ẋ = a x + u, noise intensity q: Φ = e^{ah}, Γ = (e^{ah}−1)/a, Qd = q (e^{2ah}−1)/(2a)
    a, h, q = -0.7, 0.3, 2.0
    d, Qd = c2d(StateSpace([[a]], [[1.0]]), h, Qc=[[q]])
    assert d.A[0, 0] == pytest.approx(np.exp(a * h))
    assert d.B[0, 0] == pytest.approx((np.exp(a * h) - 1) / a)
    assert Qd[0, 0] == pytest.approx(q * (np.exp(2 * a * h) - 1) / (2 * a))


def test_place_siso_repeated_and_mimo():
    # compare characteristic polynomials: repeated poles are ill-conditioned as eigenvalues
    K = place(A3, B3, [-0.5, -0.5, -0.5])
    np.testing.assert_allclose(np.poly(A3 - B3 @ K), np.poly([-0.5] * 3), atol=1e-10)
    K = place(A3, B3, [-0.2 + 0.3j, -0.2 - 0.3j, -1.0])
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A3 - B3 @ K)),
                               np.sort_complex([-1.0, -0.2 - 0.3j, -0.2 + 0.3j]), atol=1e-8)
    A, B = rng.normal(size=(3, 3)), rng.normal(size=(3, 2))
    K = place(A, B, [-1, -2 + 1j, -2 - 1j])
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A - B @ K)),
                               np.sort_complex([-1, -2 - 1j, -2 + 1j]), atol=1e-8)


@pytest.mark.parametrize("zeta", [0.3, 0.7, 1.0, 1.5])
def test_bandwidth_of_second_order(zeta):
    wb = 0.3
    wn = omega_n_from_bandwidth(zeta, wb)
    assert bandwidth([wn**2], [1, 2 * zeta * wn, wn**2]) == pytest.approx(wb, rel=1e-9)
    if zeta == 1.0:
        assert wn == pytest.approx(0.3 / np.sqrt(np.sqrt(2) - 1), rel=1e-14)


def test_lyapunov_certificate_rate_and_family():
    k1, k2 = 2.0, 3.0
    A = np.array([[-k1, 1], [-1, -k2]])
    c = lyapunov_certificate(A)
    # eigenvalues (-5 ± j sqrt(3))/2 ... real part -2.5: the best quadratic rate is the spectral abscissa
    assert c.rate == pytest.approx(2.5, rel=1e-3)
    margin, pd = verify(c.P, [A], c.rate)
    assert pd and margin <= 1e-7
    # the reported margin is the inequality at the reported rate, by hand in numpy
    Pc = c.P
    by_hand = np.linalg.eigvalsh(A.T @ Pc + Pc @ A + 2 * c.rate * Pc).max() / np.linalg.eigvalsh(
        Pc).min()
    assert c.margin == pytest.approx(by_hand, abs=1e-9)
    # normalised as documented: lambda_min(P) = 1
    assert np.linalg.eigvalsh(c.P).min() == pytest.approx(1.0, rel=1e-12)
    # verify's positive-definiteness flag says no to an indefinite P (eigenvalues 1, -0.5),
    # whatever the inequality
    assert not verify(np.diag([1.0, -0.5]), [-np.eye(2)], 0.1)[1]
    # a family sharing P = I with rate min(k): certify rate 1.9 for both
    A2 = np.array([[-k1, 0.5], [-0.5, -k2]])
    c2 = lyapunov_certificate([A, A2], rate=1.9)
    # independent check: P > 0 and AᵢᵀP + PAᵢ + 2λP ⪯ 0 for both matrices
    assert np.linalg.eigvalsh(c2.P).min() > 0
    for Ai in (A, A2):
        assert np.linalg.eigvalsh(Ai.T @ c2.P + c2.P @ Ai + 2 * 1.9 * c2.P).max() <= 1e-7
    # and the rate the family cannot have (above the spectral abscissa of A) is refused
    with pytest.raises(DesignError):
        lyapunov_certificate([A, A2], rate=2.6)
    with pytest.raises(DesignError, match="not Hurwitz"):
        lyapunov_certificate(np.array([[0.1, 0], [0, -1]]))


def test_to_control_when_installed():
    control = pytest.importorskip("control")
    s = StateSpace(A3, B3, [[1, 0, 0]], state_names=["y_e", "psi", "r"])
    cs = s.to_control()
    assert isinstance(cs, control.StateSpace)
    np.testing.assert_allclose(np.sort_complex(np.asarray(cs.poles())), np.sort_complex(s.poles()))


@pytest.mark.parametrize("T,K,U", [(1e6, 0.1, 10.0), (22.0, 1e-9, 10.0), (22.0, 0.1, 1e6)])
def test_pbh_does_not_depend_on_units(T, K, U):
    # the Nomoto cross-track model is controllable for every finite T, U and K != 0
    A = np.array([[0, U, 0], [0, 0, 1], [0, 0, -1 / T]])
    B = np.array([[0], [0], [K / T]])
    assert is_stabilisable(A, B)
    K_, S, E = lqr(A, B, np.diag([1.0, 0, 0]), 1.0)
    assert np.all(E.real < 0)


@pytest.mark.parametrize("zeta", [50.0, 1e3])
def test_bandwidth_formula_stays_accurate_for_large_zeta(zeta):
    wn = omega_n_from_bandwidth(zeta, 0.3)
    # |H(jω_b)| = 1/√2 evaluated directly for the second-order loop
    s = 0.3j
    H = wn**2 / (s**2 + 2 * zeta * wn * s + wn**2)
    assert abs(H) == pytest.approx(1 / np.sqrt(2), rel=1e-9)


def test_lyapunov_certificate_refuses_a_solver_P_that_does_not_verify(monkeypatch):
    """The numpy re-verification is the only guard against a wrong solver answer: feed it one.

    A = [[-1, 10], [0, -1]] is Hurwitz, but P = I does not certify it: AᵀI + IA = [[-2, 10],
    [10, -2]] has the eigenvalue 8 > 0 (by hand). A solver returning I must be refused.
    """
    import gnc_sym.lyapunov as lyap

    A = np.array([[-1.0, 10.0], [0.0, -1.0]])
    assert np.linalg.eigvalsh(A.T + A).max() == pytest.approx(8.0)
    monkeypatch.setattr(lyap, "_solve", lambda As, rate, solver: np.eye(As[0].shape[0]))
    with pytest.raises(DesignError, match="does not verify"):
        lyap.lyapunov_certificate(A, rate=0.1)
    with pytest.raises(DesignError, match="does not verify"):
        lyap.lyapunov_certificate(A)            # the bisection path as well
    # a P that is not positive definite is refused too, even where the LMI itself holds: for the
    # UNSTABLE A = diag(−1, 1), P = diag(−1, 2) is normalised by λ_min = −1 to P' = diag(1, −2),
    # and AᵀP' + P'A + 0.2 P' = diag(−1.8, −4.4) ⪯ 0 (by hand) — only "P ≻ 0" rejects it
    Au = np.diag([-1.0, 1.0])
    Pn = np.diag([1.0, -2.0])
    assert np.linalg.eigvalsh(Au.T @ Pn + Pn @ Au + 0.2 * Pn).max() < 0
    monkeypatch.setattr(lyap, "_solve", lambda As, rate, solver: np.diag([-1.0, 2.0]))
    with pytest.raises(DesignError, match="does not verify"):
        lyap.lyapunov_certificate(Au, rate=0.1)
    # and the true certificate of the same A (solver restored) verifies by hand
    monkeypatch.undo()
    c = lyap.lyapunov_certificate(A, rate=0.1)
    assert np.linalg.eigvalsh(c.P).min() > 0
    assert np.linalg.eigvalsh(A.T @ c.P + c.P @ A + 0.2 * c.P).max() <= 1e-7 * np.abs(c.P).max()


def test_augment_integral_refuses_clashes_and_unknown_outputs_by_name():
    """A depth state z (Fossen's notation) and an integral called z: refused at the call, naming
    both and name=; an unknown output is named with a suggestion, not `'depth' is not in list`."""
    from gnc_sym.errors import ModelError

    sys = StateSpace(A3, B3, [[1, 0, 0]], state_names=["z", "w", "q"], output_names=["z_m"])
    with pytest.raises(ModelError, match=r"integral state 'z' of output 'z_m' clashes with the "
                                         r"state 'z'.*name="):
        augment_integral(sys, "z_m", name="z")
    ok = augment_integral(sys, "z_m")
    assert ok.state_names == ["int_z_m", "z", "w", "q"]
    with pytest.raises(ModelError, match=r"output 'depth' is not an output .*outputs: z_m"):
        augment_integral(sys, "depth")
    with pytest.raises(ModelError, match=r"output 'z_n' is not an output.*did you mean 'z_m'"):
        augment_integral(sys, "z_n")
    with pytest.raises(ModelError, match="name= gives 2 names for 1"):
        augment_integral(sys, "z_m", name=["a", "b"])
    sys2 = StateSpace(A3, B3, [[1, 0, 0]], state_names=["y_e", "psi", "int_y_e"],
                      output_names=["y_e"])
    with pytest.raises(ModelError, match=r"clashes with the state 'int_y_e'.*default name"):
        augment_integral(sys2, "y_e")


def test_augment_integral_model_default_name_and_clash():
    from gnc_sym.errors import ParameterError
    from gnc_sym.model import Model
    from gnc_sym.models.registry import augment_integral_model

    m = Model("auv")
    z, w = m.state("z", "m"), m.state("w", "m/s")
    m.set_dynamics(z=w, w=-w)
    a = augment_integral_model(m, "z")
    assert a.state_names == ["int_z", "z", "w"]
    assert a.xdot({"int_z": 0, "z": 2.0, "w": 0.5}).tolist() == [2.0, 0.5, -0.5]
    with pytest.raises(ParameterError, match=r"parameter 'name': integral state 'w' .*clashes"):
        augment_integral_model(m, "z", name="w")


def test_dlqr_and_lqe_refuse_non_finite_and_misshapen_data_by_name():
    """dlqr and lqe check their data as lqr does (one rule, gnc_sym.design._lq_data / check_matrix):
    a NaN entry or a wrong shape is a ParameterError naming the matrix and the entry."""
    from gnc_sym.design import dlqr, lqe
    from gnc_sym.errors import ParameterError

    A, B = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0], [0.1]])
    with pytest.raises(ParameterError, match=r"'A'.*A\[1,0\] = nan"):
        dlqr([[1.0, 0.1], [np.nan, 1.0]], B, np.eye(2), [[1.0]])
    with pytest.raises(ParameterError, match="'Q': must be 2x2"):
        dlqr(A, B, np.eye(3), [[1.0]])
    with pytest.raises(ParameterError, match=r"'C'.*C\[0,1\] = inf"):
        lqe(A, np.eye(2), [[1.0, np.inf]], np.eye(2), [[1.0]])
    with pytest.raises(ParameterError, match="'G': must be 2x"):
        lqe(A, np.eye(3), [[1.0, 0.0]], np.eye(3), [[1.0]])
