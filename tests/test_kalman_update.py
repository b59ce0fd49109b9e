"""Measurement updates of the Kalman filters: Joseph form and Bierman's UD form.

Independent references: the scalar closed form p0 r / (p0 + r) of a precise fix after a huge
prior, an exact rational (SymPy) posterior for Grewal & Andrews' ill-conditioned example, and a
batch Joseph update written here in numpy.
"""
import numpy as np
import pytest
import sympy as sp

from gnc_sym import estimation as est
from gnc_sym.errors import ParameterError
from gnc_sym.model import Model

UPDATES = ["joseph", "ud"]


def _kf(H, r, update, n=None):
    H = np.atleast_2d(H)
    n = n or H.shape[1]
    return est.discrete_kalman_filter(np.eye(n), np.zeros((n, 1)), H, np.zeros((n, n)), r,
                                      update=update)


def _upd(kf, x, P, z, mask=None):
    mask = np.ones(len(z)) if mask is None else mask
    xu, Pu = kf.update(x, P, z, [0.0], np.zeros(0), mask)
    return np.array(xu).ravel(), np.array(Pu)


def _numpy_batch(x, P, z, H, r):
    """Batch update with the Joseph form (numpy): the sequential scalar update equals it for a
    diagonal R ([BS01] §7.4)."""
    R = np.diag(r)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    IKH = np.eye(len(x)) - K @ H
    return x + K @ (z - H @ x), IKH @ P @ IKH.T + K @ R @ K.T


@pytest.mark.parametrize("update", UPDATES)
@pytest.mark.parametrize("p0", [1e8, 1e9, 1e10, 1e11, 1e12])
def test_precise_fix_after_a_huge_prior(update, p0):
    """P = diag(p0, 1), h = [1, 0], r = 1: exactly p⁺ = p0 r/(p0 + r), the other variance kept.

    The short form P⁺ = (I − K hᵀ) P computes 1 − p0/(p0 + 1) by cancellation and is wrong in the
    (p0 · eps)-th digit (2e-5 relative at p0 = 1e12); Joseph and UD are exact to round-off.
    """
    kf = _kf([[1.0, 0.0]], [1.0], update)
    x, P = _upd(kf, np.array([0.0, 0.5]), np.diag([p0, 1.0]), np.array([3.0]))
    assert P[0, 0] == pytest.approx(p0 / (p0 + 1.0), rel=1e-12)
    assert P[1, 1] == 1.0 and P[0, 1] == 0.0 and P[1, 0] == 0.0
    assert x[0] == pytest.approx(3.0 * p0 / (p0 + 1.0), rel=1e-14)
    assert x[1] == 0.5


def _grewal_andrews_exact(delta):
    """Exact posterior of P0 = I3, H = [[1,1,1],[1,1,1+δ]], R = δ² I2, in rational arithmetic."""
    d = sp.Rational(delta)  # the float δ as an exact rational
    H = sp.Matrix([[1, 1, 1], [1, 1, 1 + d]])
    R = d ** 2 * sp.eye(2)
    P0 = sp.eye(3)
    K = P0 * H.T * (H * P0 * H.T + R).inv()
    return np.array((P0 - K * H * P0).evalf(30).tolist(), dtype=float)


@pytest.mark.parametrize("delta", [1e-6, 1e-8, 1e-9])
def test_ud_stays_psd_on_grewal_andrews_ill_conditioned_example(delta):
    H = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0 + delta]])
    kf = _kf(H, [delta ** 2] * 2, "ud")
    _, P = _upd(kf, np.zeros(3), np.eye(3), np.zeros(2))
    ev = np.linalg.eigvalsh(P)
    assert ev.min() >= -1e-12 * ev.max()
    assert np.all(np.diag(P) >= 0)
    # and it is the right matrix: the exact posterior tends to [[.625, -.375, 0], [., .625, 0],
    # [0, 0, .5]]; the UD result agrees with it to far better than the Joseph form does
    np.testing.assert_allclose(P, _grewal_andrews_exact(delta), atol=1e-6)


def test_joseph_loses_definiteness_on_the_ill_conditioned_example():
    """Why "ud" exists: at δ = 1e-8 the Joseph form returns a clearly indefinite covariance."""
    delta = 1e-8
    H = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0 + delta]])
    _, P = _upd(_kf(H, [delta ** 2] * 2, "joseph"), np.zeros(3), np.eye(3), np.zeros(2))
    assert np.linalg.eigvalsh(P).min() < -1e-6


@pytest.mark.parametrize("seed", range(6))
def test_ud_equals_joseph_and_batch_on_well_conditioned_problems(seed):
    rng = np.random.default_rng(100 + seed)
    n, m = int(rng.integers(2, 7)), int(rng.integers(1, 4))
    A = rng.normal(size=(n, n))
    P = A @ A.T + 0.5 * np.eye(n)
    H = rng.normal(size=(m, n))
    r = rng.uniform(0.2, 2.0, m)
    x, z = rng.normal(size=n), rng.normal(size=m)
    xj, Pj = _upd(_kf(H, r, "joseph"), x, P, z)
    xu, Pu = _upd(_kf(H, r, "ud"), x, P, z)
    scale = np.abs(Pj).max()
    np.testing.assert_allclose(Pu, Pj, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(xu, xj, rtol=0, atol=1e-12 * np.abs(xj).max())
    xb, Pb = _numpy_batch(x, P, z, H, r)
    np.testing.assert_allclose(Pu, Pb, rtol=0, atol=1e-11 * scale)
    np.testing.assert_allclose(xu, xb, rtol=0, atol=1e-11 * np.abs(xb).max())
    # a masked measurement is skipped exactly (mask 0/1)
    mask = np.ones(m)
    mask[0] = 0.0
    xm, Pm = _upd(_kf(H, r, "ud"), x, P, z, mask)
    if m == 1:
        np.testing.assert_allclose(Pm, P, rtol=0, atol=1e-13 * scale)
        np.testing.assert_allclose(xm, x, rtol=0, atol=1e-13)
    else:
        xb1, Pb1 = _numpy_batch(x, P, z[1:], H[1:], r[1:])
        np.testing.assert_allclose(Pm, Pb1, rtol=0, atol=1e-11 * scale)
        np.testing.assert_allclose(xm, xb1, rtol=0, atol=1e-11 * np.abs(xb1).max())


def test_ud_with_a_singular_prior():
    """A state known exactly (zero variance) stays known; the rest is updated as by Joseph."""
    P = np.diag([2.0, 0.0, 1.0])
    P[0, 2] = P[2, 0] = 0.5
    H = np.array([[1.0, 1.0, 0.0], [0.0, 0.3, 1.0]])
    r = np.array([0.4, 0.9])
    x, z = np.array([0.1, -0.2, 0.3]), np.array([1.0, -1.0])
    xu, Pu = _upd(_kf(H, r, "ud"), x, P, z)
    xb, Pb = _numpy_batch(x, P, z, H, r)
    np.testing.assert_allclose(Pu, Pb, atol=1e-13)
    np.testing.assert_allclose(xu, xb, atol=1e-13)
    assert Pu[1, 1] == 0.0


def test_ud_factor_reconstructs_P():
    import casadi as ca

    rng = np.random.default_rng(5)
    A = rng.normal(size=(4, 4))
    P = A @ A.T + np.eye(4)
    Ps = ca.SX.sym("P", 4, 4)
    U, d = est.ud_factor(Ps)
    f = ca.Function("ud", [Ps], [U, ca.vertcat(*d)])
    Un, dn = (np.array(v) for v in f(P))
    dn = dn.ravel()
    assert np.allclose(np.tril(Un, -1), 0) and np.all(np.diag(Un) == 1.0)
    np.testing.assert_allclose(Un @ np.diag(dn) @ Un.T, P, atol=1e-12)
    # the product of the pivots is det P (Sylvester), all positive
    assert np.prod(dn) == pytest.approx(np.linalg.det(P), rel=1e-10)


def test_ltv_filter_takes_the_update_option():
    m = Model("di_ltv")
    p, v = m.state("p"), m.state("v")
    a, wv, wz = m.input("a"), m.input("wv"), m.input("wz")
    k = m.param("k", 1.0)
    m.set_dynamics(p=v, v=a + wv)
    m.output("y", k * p + wz)
    ltv = est.ltv_matrices(m, ["a"], ["wv"], ["wz"])
    fj = est.ltv_kalman_filter(ltv, 0.1, [[0.2]], [0.3])
    fu = est.ltv_kalman_filter(ltv, 0.1, [[0.2]], [0.3], update="ud")
    assert fj.update_form == "joseph" and fu.update_form == "ud"
    P = np.array([[2.0, 0.3], [0.3, 1.0]])
    args = ([0.5, -0.1], P, [1.2], [0.0], [0.7], [1.0])
    for a_, b_ in zip(fj.step(*args), fu.step(*args)):
        np.testing.assert_allclose(np.array(b_), np.array(a_), rtol=1e-12, atol=1e-14)
    # the update itself against the hand formula: h = [k, 0], K = P h / (hᵀ P h + r)
    h = np.array([0.7, 0.0])
    K = P @ h / (h @ P @ h + 0.3)
    np.testing.assert_allclose(np.array(fu.update(*args)[1]), P - np.outer(K, h @ P), atol=1e-14)


@pytest.mark.parametrize("bad", ["Joseph", "sqrt", "", None])
def test_unknown_update_form_is_refused(bad):
    with pytest.raises(ParameterError, match="update"):
        _kf([[1.0, 0.0]], [1.0], bad)


def test_generated_c_of_the_ud_update_agrees_with_the_vm(private_cache):
    from gnc_sym.codegen import compile_function

    delta = 1e-8
    H = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0 + delta]])
    kf = est.discrete_kalman_filter(np.eye(3), np.zeros((3, 1)), H, 1e-3 * np.eye(3),
                                    [delta ** 2] * 2, update="ud", name="kf_ud_c")
    cf = compile_function(kf.update)
    assert cf.is_a("External")  # really generated C, not the VM fallback
    rng = np.random.default_rng(3)
    for P, x in ((np.eye(3), np.zeros(3)),
                 (np.diag([4.0, 1.0, 0.25]), rng.normal(size=3))):
        z = rng.normal(size=2)
        for mask in (np.ones(2), np.array([1.0, 0.0])):
            vm = [np.array(v) for v in kf.update(x, P, z, [0.0], np.zeros(0), mask)]
            c = [np.array(v) for v in cf(x, P, z, [0.0], np.zeros(0), mask)]
            for a_, b_ in zip(vm, c):
                np.testing.assert_allclose(b_, a_, rtol=1e-13, atol=1e-15)
