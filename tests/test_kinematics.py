"""Kinematics against rotations built here from first principles (Fossen 2021, Ch. 2)."""
import casadi as ca
import numpy as np
import pytest

from gnc_sym.errors import GncError
from gnc_sym.kinematics import J, Rzyx, Smtrx, Tzyx, ssa

rng = np.random.default_rng(1)


def Rx(a):
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def Ry(a):
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def Rz(a):
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


@pytest.mark.parametrize("k", range(20))
def test_Rzyx_is_rotation_and_product(k):
    phi, theta, psi = rng.uniform(-np.pi, np.pi, 3) * np.array([1, 0.49, 1])
    R = Rzyx(phi, theta, psi)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-13)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-13)
    np.testing.assert_allclose(R, Rz(psi) @ Ry(theta) @ Rx(phi), atol=1e-13)


def test_Rzyx_symbolic_equals_numeric():
    x = ca.SX.sym("x", 3)
    f = ca.Function("R", [x], [Rzyx(x[0], x[1], x[2])])
    a = rng.uniform(-1, 1, 3)
    np.testing.assert_allclose(np.array(f(a)), Rzyx(*a), atol=1e-14)


def _T_book(phi, theta):
    """T_Θ typed from the book (Fossen 2021, eq. 2.29)."""
    c, s, t = np.cos, np.sin, np.tan
    return np.array([[1, s(phi) * t(theta), c(phi) * t(theta)],
                     [0, c(phi), -s(phi)],
                     [0, s(phi) / c(theta), c(phi) / c(theta)]])


def test_Tzyx_textbook_and_euler_rate_identity():
    phi, theta = 0.3, -0.7
    np.testing.assert_allclose(Tzyx(phi, theta), _T_book(phi, theta), atol=1e-14)
    # Ṙ = R S(ω) with Θ̇ = T ω, checked by a central difference along Θ(t)
    Th = np.array([0.3, -0.7, 1.1])
    w = np.array([0.2, -0.1, 0.4])
    Thdot = Tzyx(Th[0], Th[1]) @ w
    h = 1e-6
    Rdot = (Rzyx(*(Th + h * Thdot)) - Rzyx(*(Th - h * Thdot))) / (2 * h)
    np.testing.assert_allclose(Rdot, Rzyx(*Th) @ Smtrx(w), atol=1e-8)


@pytest.mark.parametrize("theta", [np.pi / 2, -np.pi / 2])
def test_Tzyx_singularity_raises(theta):
    with pytest.raises(GncError, match="singularity"):
        Tzyx(0.1, theta)


def test_J_block_diagonal():
    eta = np.array([1, 2, 3, 0.1, 0.2, 0.3])
    M = J(eta)
    np.testing.assert_allclose(M[:3, :3], Rz(0.3) @ Ry(0.2) @ Rx(0.1), atol=1e-13)
    np.testing.assert_allclose(M[:3, 3:], 0)
    np.testing.assert_allclose(M[3:, 3:], Tzyx(0.1, 0.2))


def test_Smtrx_cross_product():
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(Smtrx(a) @ b, np.cross(a, b), atol=1e-14)
    np.testing.assert_allclose(Smtrx(a), -Smtrx(a).T)


@pytest.mark.parametrize("a,expected", [(0.0, 0.0), (np.pi + 0.1, -np.pi + 0.1),
                                        (-np.pi - 0.1, np.pi - 0.1), (7.0, 7.0 - 2 * np.pi),
                                        (-3.0, -3.0), (2.5, 2.5), (-2.5, -2.5),
                                        (9.0, 9.0 - 2 * np.pi), (np.pi, -np.pi)])
def test_ssa_numeric_and_symbolic(a, expected):
    assert ssa(a) == pytest.approx(expected, abs=1e-12)
    x = ca.SX.sym("x")
    assert float(ca.Function("s", [x], [ssa(x)])(a)) == pytest.approx(expected, abs=1e-12)


def test_Hmtrx_moves_velocity_to_another_point():
    from gnc_sym.kinematics import Hmtrx

    r = np.array([1.0, -2.0, 0.5])
    nu = rng.normal(size=6)
    # velocity of the point P = O + r: v_P = v_O + ω × r, ω unchanged (rigid body)
    v_P = nu[:3] + np.cross(nu[3:], r)
    np.testing.assert_allclose(Hmtrx(r) @ nu, np.r_[v_P, nu[3:]], atol=1e-13)
    np.testing.assert_allclose(np.linalg.inv(Hmtrx(r)), Hmtrx(-r), atol=1e-13)


def test_Smtrx_of_symbols_and_of_lists_is_the_cross_product():
    """S(a) b = a x b for a CasADi vector, a list of CasADi scalars (mixed with a number), and a
    plain list of numbers (numpy out, not CasADi)."""
    import casadi as ca

    rng = np.random.default_rng(3)
    a, b = rng.normal(size=3), rng.normal(size=3)
    s = ca.SX.sym("a", 3)
    f = ca.Function("S", [s], [Smtrx(s)])
    np.testing.assert_allclose(np.array(f(a)) @ b, np.cross(a, b), atol=1e-14)
    y = ca.SX.sym("y")
    g = ca.Function("S", [y], [Smtrx([a[0], y, a[2]])])
    np.testing.assert_allclose(np.array(g(a[1])) @ b, np.cross(a, b), atol=1e-14)
    plain = Smtrx(list(a))
    assert isinstance(plain, np.ndarray)
    np.testing.assert_allclose(plain @ b, np.cross(a, b), atol=1e-14)


def test_Hmtrx_of_symbols_equals_the_numeric_one():
    import casadi as ca
    from gnc_sym.kinematics import Hmtrx

    r = np.array([1.5, -0.4, 2.0])
    s = ca.SX.sym("r", 3)
    H = np.array(ca.Function("H", [s], [Hmtrx(s)])(r))
    assert H.shape == (6, 6)
    nu = np.array([2.0, 0.3, -0.1, 0.05, -0.02, 0.1])
    np.testing.assert_allclose(H @ nu, np.r_[nu[:3] + np.cross(nu[3:], r), nu[3:]], atol=1e-13)


def test_ssa_keeps_the_shape_of_its_argument():
    assert type(ssa(3 * np.pi)) is float and ssa(3 * np.pi) == pytest.approx(-np.pi)
    out = ssa(np.array([0.5, 3 * np.pi, -4.0]))
    assert isinstance(out, np.ndarray) and out.shape == (3,)
    np.testing.assert_allclose(out, [0.5, -np.pi, 2 * np.pi - 4.0], atol=1e-12)


@pytest.mark.parametrize("sym", [ca.SX, ca.MX])
def test_J_of_symbols_is_the_6x6_block_diagonal(sym):
    """J(η) for SX and MX η: 6 x 6, diag(R_zyx, T_Θ) with zero off-diagonal blocks (Fossen 2021,
    eq. 2.40), evaluated against the rotations and T typed from the book."""
    eta = sym.sym("eta", 6)
    M = J(eta)
    assert M.shape == (6, 6) and isinstance(M, sym)
    e = np.array([1.0, -2.0, 3.0, 0.1, -0.4, 0.3])
    got = np.array(ca.Function("J", [eta], [M])(e))
    want = np.zeros((6, 6))
    want[:3, :3] = Rz(e[5]) @ Ry(e[4]) @ Rx(e[3])
    want[3:, 3:] = _T_book(e[3], e[4])
    np.testing.assert_allclose(got, want, atol=1e-13)


def test_symbolic_rotations_use_casadi_not_numpy():
    """Rzyx, Tzyx and J of CasADi symbols are built with CasADi's functions: numpy's on a CasADi
    value is a legacy path that CasADi warns about (FutureWarning, casadi #2959)."""
    import warnings

    x = ca.SX.sym("x", 6)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Rzyx(x[3], x[4], x[5]), Tzyx(x[3], x[4]), J(x)
        y = ca.MX.sym("y", 3)
        Rzyx(y[0], y[1], y[2]), Tzyx(y[0], y[1])
