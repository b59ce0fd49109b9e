"""control.state_feedback: refusals at the call naming the argument, actuator limits, output
renaming and anti-windup, against a saturated case worked by hand and an independent scipy
integration of the same equations written in numpy."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gnc_sym.control import state_feedback
from gnc_sym.errors import ModelError, ParameterError
from gnc_sym.linear import StateSpace, augment_integral
from gnc_sym.model import Model, interconnect
from gnc_sym.simulate import simulate

KZ, KX, UMAX, TT = 0.5, 1.0, 1.0, 2.0


def integrator():
    """ẋ = u: the plant of the hand-worked case."""
    m = Model("integrator")
    x = m.state("x")
    u = m.input("u")
    m.set_dynamics(x=u)
    m.output("x_m", x)
    return m


def design():
    return augment_integral(integrator().linearise(), "x_m")      # states [int_x_m, x]


def loop(antiwindup):
    ctrl = state_feedback(design(), [[KZ, KX]], integral=["int_x_m"], limits={"u": UMAX},
                          antiwindup=antiwindup, tracking_time=TT, name=f"sf_{antiwindup}")
    return interconnect([integrator(), ctrl], name=f"aw_{antiwindup}".replace("-", "_"))


def run(antiwindup, T=8.0, h=0.01):
    step = loop(antiwindup).step(h)
    return simulate(step, {"x": -10.0, "int_x_m": 0.0}, int(round(T / h)), backend="vm")


def test_saturated_case_worked_by_hand():
    """x(0) = −10, v = −K_z z − K_x x = 10 > u_max: u = 1 and x(t) = −10 + t while saturated.
    Conditional integration holds z = 0 (v = 1 + ... stays >= 1 until x = −1 at t = 9); without
    anti-windup z(t) = ∫x = −10 t + t²/2 (−48 at t = 8): the windup. RK4 is exact for these
    polynomials in t."""
    cond, none = run("conditional"), run(None)
    np.testing.assert_allclose(cond["x"][-1], -2.0, atol=1e-12)
    np.testing.assert_allclose(cond["int_x_m"], 0.0, atol=1e-12)
    assert np.all(cond["u"] == UMAX)
    np.testing.assert_allclose(none["x"][-1], -2.0, atol=1e-12)
    np.testing.assert_allclose(none["int_x_m"][-1], -48.0, atol=1e-10)


def _rhs(antiwindup):
    """The loop's equations written again in numpy (independent of the Model)."""
    def f(t, s):
        z, x = s
        v = -KZ * z - KX * x
        u = min(max(v, -UMAX), UMAX)
        zd = x
        if antiwindup == "back-calculation":
            zd = x + (v - u) / (TT * KZ)     # İ = K_i e + (u − v)/T_t with I = −K_z z
        elif antiwindup == "conditional" and u != v:
            zd = 0.0
        return [zd, u]
    return f


@pytest.mark.parametrize("antiwindup", ["back-calculation", "conditional", None])
def test_loop_matches_an_independent_scipy_integration_through_desaturation(antiwindup):
    T = 30.0
    res = run(antiwindup, T=T, h=0.005)
    ref = solve_ivp(_rhs(antiwindup), (0, T), [0.0, -10.0], t_eval=res.t, rtol=1e-11,
                    atol=1e-12, max_step=0.01)
    np.testing.assert_allclose(res["x"], ref.y[1], atol=2e-5)
    # conditional integration switches ż from 0 to x exactly at t = 9, on a step boundary: the
    # two integrators may take that instant on either side (one sample differs by h·|x|/6)
    ok = np.abs(res.t - 9.0) > 1e-9 if antiwindup == "conditional" else slice(None)
    np.testing.assert_allclose(res["int_x_m"][ok], ref.y[0][ok], atol=2e-5)


def test_antiwindup_reduces_the_overshoot():
    """The point of anti-windup: the wound-up integrator overshoots x = 0 far more."""
    over = {a: run(a, T=40.0)["x"].max() for a in ("back-calculation", "conditional", None)}
    assert over[None] > 3.0 and over["back-calculation"] < 0.5 * over[None]
    assert over["conditional"] < 0.5 * over[None]


def test_limits_become_parameters_and_outputs_are_renamed():
    ctrl = state_feedback(design(), [[KZ, KX]], integral=["int_x_m"],
                          limits={"u": (-0.5, 2.0)}, outputs={"u": "u_c"}, name="c")
    assert ctrl.output_names == ["u_c"]
    assert ctrl.defaults()["u_c_max"] == 2.0 and ctrl.defaults()["u_c_min"] == -0.5
    h = ctrl.h
    y = lambda z, x, **p: float(h([z], [x], ctrl.param_values(p)))   # noqa: E731
    assert y(0.0, -10.0) == 2.0 and y(0.0, 10.0) == -0.5 and y(0.0, 0.3) == -0.3
    assert y(0.0, -10.0, u_c_max=5.0) == 5.0                  # a run-time parameter


def test_the_readme_rudder_stays_within_its_limit(private_cache):
    """The README's heading loop with a 35° rudder limit and back-calculation."""
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = text[text.index("## Adding a vehicle of your own"):]
    code = block[block.index("```python") + len("```python"):]
    ns = {}
    exec(compile(code[:code.index("```")], "README.md", "exec"), ns)
    assert np.abs(ns["res"]["delta"]).max() <= np.radians(35) + 1e-15
    assert np.abs(ns["res"]["delta"]).max() == pytest.approx(np.radians(35))   # it saturates


@pytest.mark.parametrize("kw,rule", [
    ({"K": [[1.0]]}, "K must be 1x2 (inputs ['u'] by states ['int_x_m', 'x']), got shape (1, 1)"),
    ({"integral": ["z"]}, "integral= 'z' is not a state of the design"),
    ({"setpoints": {"y": "y_ref"}}, "setpoints= key 'y' is not a state"),
    ({"setpoints": {"xx": "x_ref"}}, "did you mean 'x'?"),
    ({"setpoints": {"x": 3}}, "setpoints= 'x' must name a parameter"),
    ({"limits": {"delta": 0.6}}, "limits= key 'delta' is not an input"),
    ({"limits": {"u": (2.0, 1.0)}}, "limits= 'u' has u_min 2 > u_max 1"),
    ({"outputs": {"v": "w"}}, "outputs= key 'v' is not an input"),
    ({"antiwindup": "clamp", "limits": {"u": 1.0}}, "antiwindup= 'clamp' is not one of"),
    ({"antiwindup": "conditional"}, "antiwindup= needs limits="),
])
def test_refusals_name_the_argument_at_the_call(kw, rule):
    args = dict(K=[[KZ, KX]], integral=["int_x_m"])
    args.update(kw)
    with pytest.raises(ModelError) as e:
        state_feedback(design(), **args)
    assert rule in str(e.value)


def test_negative_limit_is_refused_by_name():
    with pytest.raises(ParameterError, match=r"limits\['u'\]': must be > 0"):
        state_feedback(design(), [[KZ, KX]], limits={"u": -1.0})


def test_two_input_back_calculation_uses_the_pseudo_inverse():
    """Two inputs, one integral state: ż = e − K_z⁺ (v − u)/T_t with K_z⁺ = K_zᵀ/(K_zᵀK_z)."""
    sys = StateSpace(np.zeros((2, 2)), np.eye(2), state_names=["z", "x"],
                     input_names=["a", "b"])
    sys.A[0, 1] = 1.0
    Kg = np.array([[1.0, 2.0], [3.0, 4.0]])
    c = state_feedback(sys, Kg, integral=["z"], limits={"a": 1.0}, antiwindup="back-calculation",
                       tracking_time=2.0)
    z, x = 0.1, -5.0
    v = -Kg @ [z, x]
    u = np.array([min(max(v[0], -1), 1), v[1]])
    kz = Kg[:, 0]
    ref = x + kz @ (v - u) / (kz @ kz) / 2.0
    assert float(c.f([z], [x], c.param_values())) == pytest.approx(ref, rel=1e-12)


def test_units_travel_from_the_model_to_the_controller_and_are_checked():
    from gnc_sym import units

    def yaw(rudder_unit):
        m = Model("yaw")
        psi, r = m.state("psi", "rad"), m.state("r", "rad/s")
        d = m.input("delta", rudder_unit)
        m.set_dynamics(psi=r, r=(0.1 * d - r) / 20.0)
        m.output("psi_m", psi, unit="rad")
        return m

    aug = augment_integral(yaw("rad").linearise(), "psi_m")
    c = state_feedback(aug, [[0.01, 1.0, 10.0]], integral=["int_psi_m"],
                       setpoints={"psi": "psi_ref"}, limits={"delta": 0.6})
    assert c.var("psi_ref").unit == "rad" and c.var("int_psi_m").unit == "rad s"
    assert c.var("delta_max").unit == "rad" and c.output_units["delta"] == "rad"
    assert units.factor(c.var("K_delta_r").unit, "s") == 1.0          # rad/(rad/s) = s
    assert interconnect([yaw("rad"), c]).input_names == []
    with pytest.raises(ModelError, match="signal 'delta' is in 'rad' as the output of "
                                         "'state_feedback' and in 'deg'"):
        interconnect([yaw("deg"), c])
