"""One rule for missing values (issue 21, item 8): a dict that leaves a name out is refused by
name in linearise and simulate alike, unless fill= gives the value explicitly; parameters by
name as a dict consistent with defaults(); the Kalman filter's numeric run returns numpy."""
from __future__ import annotations

import numpy as np
import pytest

from gnc_sym import estimation as est
from gnc_sym.errors import ModelError, ParameterError
from gnc_sym.model import Model
from gnc_sym.simulate import simulate


def pendulum():
    """θ̇ = ω, ω̇ = −(g/L) sin θ + u."""
    import casadi as ca

    m = Model("pendulum")
    th, om = m.state("theta", "rad"), m.state("omega", "rad/s")
    u = m.input("u", "rad/s^2")
    g, L = m.param("g", 9.81, "m/s^2"), m.param("L", 2.0, "m", domain="positive")
    m.set_dynamics(theta=om, omega=-(g / L) * ca.sin(th) + u)
    return m


def test_linearise_and_simulate_refuse_a_state_left_out_the_same_way():
    m = pendulum()
    for call in (lambda: m.linearise({"theta": 0.1}, {"u": 0.0}),
                 lambda: simulate(m.step(0.1), {"theta": 0.1}, 3, inputs={"u": np.zeros(3)},
                                  backend="vm")):
        with pytest.raises(ModelError, match=r"no value for state 'omega'; give every state by "
                                             r"name, or fill=0"):
            call()
    with pytest.raises(ModelError, match="no value for input 'u'"):
        m.linearise({"theta": 0.1, "omega": 0.0}, {})


def test_fill_gives_the_left_out_values_explicitly():
    m = pendulum()
    sys = m.linearise({"theta": np.pi}, {}, fill=0.0)   # upright: A21 = +g/L (by hand)
    np.testing.assert_allclose(sys.A, [[0, 1], [9.81 / 2.0, 0]], rtol=1e-15, atol=1e-15)
    origin = m.linearise()                               # omitted: the origin
    np.testing.assert_allclose(origin.A, [[0, 1], [-9.81 / 2.0, 0]], rtol=1e-15)
    a = simulate(m.step(0.1), {"theta": 0.1}, 5, inputs={"u": np.zeros(5)}, backend="vm",
                 fill=0.0)
    b = simulate(m.step(0.1), {"theta": 0.1, "omega": 0.0}, 5, inputs={"u": np.zeros(5)},
                 backend="vm")
    np.testing.assert_array_equal(a.x, b.x)
    with pytest.raises(ModelError, match="'fill' must be finite"):
        m.linearise({"theta": 0.0}, {}, fill=float("nan"))


def test_param_dict_and_defaults_agree_by_name():
    m = pendulum()
    assert m.defaults() == {"g": 9.81, "L": 2.0}
    assert m.param_dict() == m.defaults()
    d = m.param_dict({"L": 3.0})
    assert d == {"g": 9.81, "L": 3.0} and list(d) == m.param_names
    np.testing.assert_array_equal(m.param_values({"L": 3.0}), list(d.values()))
    with pytest.raises(ParameterError, match="'L': must be > 0"):
        m.param_dict({"L": -1.0})


def test_kalman_filter_numeric_run_is_numpy_and_the_running_mean():
    """A random constant, z_k = x + v_k: x̂_k is the weighted mean, P_k = P0 r/(r + k P0)."""
    kf = est.discrete_kalman_filter([[1.0]], [[0.0]], [[1.0]], [[0.0]], [0.5], names=["x"])
    z = np.array([[1.2], [0.7], [1.1], [0.9]])
    out = kf.filter(z, [0.0], [[2.0]])
    assert all(isinstance(out[k], np.ndarray) for k in ("x_post", "P_post", "x_prior",
                                                         "P_prior"))
    k = np.arange(1, 5)
    np.testing.assert_allclose(out["P_post"][:, 0, 0], 2.0 * 0.5 / (0.5 + 2.0 * k), rtol=1e-14)
    np.testing.assert_allclose(out["x_post"][:, 0], np.cumsum(z[:, 0]) / 0.5 / (0.5 + k / 0.5),
                               rtol=1e-14)
    assert out["x_prior"].shape == (5, 1) and out["names"] == ["x"]
    with pytest.raises(ParameterError, match="'z': must have 1 columns"):
        kf.filter(np.zeros((3, 2)), [0.0], [[1.0]])
