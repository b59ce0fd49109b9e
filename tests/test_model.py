"""Model: exact linearisation against hand-derived Jacobians and central differences."""
import casadi as ca
import numpy as np
import pytest

from gnc_sym.errors import ParameterError
from gnc_sym.model import Model


def pendulum():
    m = Model("pendulum")
    th, om = m.state("theta", "rad"), m.state("omega", "rad/s")
    tau = m.input("tau", "N m")
    g = m.param("g", 9.81, "m/s^2", domain="positive")
    L = m.param("L", 2.0, "m", domain="positive")
    c = m.param("c", 0.3, "1/s", domain="nonnegative")
    m.set_dynamics(theta=om, omega=-g / L * ca.sin(th) - c * om * ca.fabs(om) + tau * ca.cos(th))
    m.output("x_tip", L * ca.sin(th))
    return m


def hand_jacobians(x, u, g=9.81, L=2.0, c=0.3):
    th, om = x
    A = np.array([[0, 1], [-g / L * np.cos(th) - u * np.sin(th), -2 * c * abs(om)]])
    B = np.array([[0], [np.cos(th)]])
    C = np.array([[L * np.cos(th), 0]])
    return A, B, C


@pytest.mark.parametrize("x0,u0", [([0.3, 0.5], 0.2), ([-1.0, -0.7], 1.5), ([2.0, 0.1], -0.4)])
def test_linearise_matches_hand_and_central_difference(x0, u0):
    m = pendulum()
    ss = m.linearise(x0, [u0])
    A, B, C = hand_jacobians(x0, u0)
    np.testing.assert_allclose(ss.A, A, atol=1e-12)
    np.testing.assert_allclose(ss.B, B, atol=1e-12)
    np.testing.assert_allclose(ss.C, C, atol=1e-12)
    h = 1e-6
    Afd = np.column_stack([(m.xdot(np.add(x0, h * e), [u0]) - m.xdot(np.subtract(x0, h * e), [u0]))
                           / (2 * h) for e in np.eye(2)])
    np.testing.assert_allclose(ss.A, Afd, atol=1e-6)
    assert ss.state_names == ["theta", "omega"] and ss.output_names == ["x_tip"]


def test_parameters_override_substitute_and_checks():
    m = pendulum()
    ss = m.linearise([0, 0], [0], p={"L": 1.0})
    assert ss.A[1, 0] == pytest.approx(-9.81)
    m2 = m.substitute(g=1.0)
    assert m2.param_names == ["L", "c"]
    assert m2.linearise([0, 0], [0]).A[1, 0] == pytest.approx(-0.5)
    with pytest.raises(ParameterError, match="parameter 'L': must be > 0"):
        m.param_values({"L": -1})
    with pytest.raises(ParameterError, match="parameter 'Lx'.*unknown"):
        m.param_values({"Lx": 1})
    with pytest.raises(ParameterError, match="must be a number"):
        m.param_values({"L": "abc"})


def test_steady_state_first_order():
    m = Model("lag")
    r = m.state("r")
    d = m.input("delta")
    T, K = m.param("T", 22.0, domain="positive"), m.param("K", 0.1, domain="nonzero")
    m.set_dynamics(r=(K * d - r) / T)
    assert m.steady_state([0.2])[0] == pytest.approx(0.02, rel=1e-12)


def test_sympy_view_is_derived_from_the_casadi_expression():
    import sympy as sp

    view = pendulum().to_sympy()
    th, om, tau, g, L, c = sp.symbols("theta omega tau g L c")
    hand = -g / L * sp.sin(th) - c * om * sp.Abs(om) + tau * sp.cos(th)
    assert sp.simplify(view["omega"] - hand) == 0
    assert view["theta"] == om
    assert sp.simplify(view["x_tip"] - L * sp.sin(th)) == 0
