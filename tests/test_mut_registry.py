"""models/registry.py (the model registry) against values worked by hand (issue 24, mutation score).

Independent values: the closed loops' right-hand sides written out with ``math`` (the Nomoto
ship T r_dot + r = K sat(delta), the PD law delta = -Kp ssa(psi - psi_d) - Kd r, lookahead LOS
psi_d = chi_p + atan(-y_e / Delta); Fossen 2021 §7.2, §12.4.2, §15.3), the 1f gains
Kp = T w_n^2 / K, Kd = (2 zeta w_n T - 1) / K with w_n = 0.3 / sqrt(sqrt(2) - 1) evaluated by
hand, and a draining tank h_dot = q_in - a h whose trim h = q_in / a is exact. Cheap: only
the ship models are built.
"""
import math

import casadi as ca
import numpy as np
import pytest

from gnc_sym.errors import ParameterError
from gnc_sym.model import Model
from gnc_sym.models import registry as R

DMAX = math.radians(35.0)


def _f(m, x, p=None, u=()):
    return np.array(m.f(np.asarray(x, float), np.asarray(u, float),
                        m.param_values(p))).ravel()


def _ssa(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


@pytest.fixture
def tank():
    """A draining tank h_dot = q_in - a h registered for one test (trim: h = q_in / a)."""
    def make():
        m = Model("tank", description="draining tank")
        h = m.state("h", unit="m")
        q = m.input("q_in", unit="m/s")
        a = m.param("a", 0.5, unit="1/s", domain="positive")
        m.set_dynamics(h=q - a * h)
        m.output("level", 2 * h, unit="m")
        return m
    spec = R.TrimSpec("steady level", free=["h"], residuals=["h"])
    R.register("tank-t", make, "a draining tank", "by hand", trim=spec, fixed={"a": 0.5})
    yield "tank-t"
    R.unregister("tank-t")


# -- the composed models ------------------------------------------------------------------------

def test_design_gains_are_the_1f_gains_by_hand():
    wn = 0.3 / math.sqrt(math.sqrt(2.0) - 1.0)       # 0.46613...
    assert R._design_gains() == pytest.approx((22 * wn ** 2 / 0.1, (2 * wn * 22 - 1) / 0.1),
                                              rel=1e-14)
    assert R._design_gains()[0] == pytest.approx(47.8014285, rel=1e-8)


@pytest.mark.parametrize("psi, r, psi_d", [(0.1, 0.01, 0.0), (3 * math.pi / 2, 0.0, 0.0),
                                           (0.002, -0.001, 0.003), (-0.5, 0.02, 0.4)])
def test_heading_pd_loop_is_the_nomoto_ship_under_pd(psi, r, psi_d):
    m = R.heading_pd_loop()
    assert m.state_names == ["psi", "r"] and m.input_names == [] and m.output_names == ["delta"]
    Kp, Kd = R._design_gains()
    assert dict(zip(m.param_names, m.param_values())) == pytest.approx(
        {"T": 22.0, "K": 0.1, "delta_max": DMAX, "Kp": Kp, "Kd": Kd, "psi_d": 0.0}, rel=1e-15)
    assert m.var("Kp").domain == "positive" and m.var("Kd").domain == "nonnegative"
    assert m.var("Kd").unit == "s" and m.var("psi_d").unit == "rad"
    T, K = 30.0, 0.2                                 # not the defaults
    p = {"T": T, "K": K, "psi_d": psi_d, "Kp": 2.0, "Kd": 10.0}
    delta = -2.0 * _ssa(psi - psi_d) - 10.0 * r
    sat = max(-DMAX, min(delta, DMAX))
    assert _f(m, [psi, r], p) == pytest.approx([r, (K * sat - r) / T], rel=1e-13, abs=1e-16)
    y = np.array(m.h([psi, r], np.zeros(0), m.param_values(p))).ravel()
    assert y == pytest.approx([delta], rel=1e-13)


@pytest.mark.parametrize("y_e, psi, r, chi_p", [(30.0, 0.05, 0.001, 0.0), (-400.0, 0.2, 0.0, 1.0),
                                                (5.0, -0.01, -0.002, -0.3)])
def test_los_loop_is_cross_track_under_los_and_pd(y_e, psi, r, chi_p):
    m = R.los_loop()
    assert m.state_names == ["y_e", "psi", "r"] and m.output_names == ["delta", "psi_d"]
    d = dict(zip(m.param_names, m.param_values()))
    Kp0, Kd0 = R._design_gains()
    assert d == pytest.approx({"T": 22.0, "K": 0.1, "delta_max": DMAX, "U": 5.0, "chi_p": 0.0,
                               "Kp": Kp0, "Kd": Kd0, "Delta": 100.0}, rel=1e-15)
    assert m.var("Delta").domain == "positive" and m.var("Kp").unit == "rad/rad"
    p = {"U": 3.0, "chi_p": chi_p, "Delta": 50.0, "Kp": 1.5, "Kd": 8.0}
    psi_d = chi_p + math.atan(-y_e / 50.0)
    delta = -1.5 * _ssa(psi - psi_d) - 8.0 * r
    sat = max(-DMAX, min(delta, DMAX))
    want = [3.0 * math.sin(psi - chi_p), r, (0.1 * sat - r) / 22.0]
    assert _f(m, [y_e, psi, r], p) == pytest.approx(want, rel=1e-13, abs=1e-16)
    y = np.array(m.h([y_e, psi, r], np.zeros(0), m.param_values(p))).ravel()
    assert y == pytest.approx([delta, psi_d], rel=1e-13)


def test_integral_model_prepends_z_dot_equal_to_the_state():
    m0 = Model("two", description="two states")
    x1, x2 = m0.state("x1", unit="m"), m0.state("x2")
    u = m0.input("u", unit="N")
    a = m0.param("a", 3.0, unit="1/s", domain="positive", doc="rate")
    m0.set_dynamics(x1=x2, x2=-a * x1 + u)
    m0.output("y", x1 + 2 * x2, unit="m")
    m = R.augment_integral_model(m0, "x2")
    assert m.name == "two_integral" and m.state_names == ["int_x2", "x1", "x2"]
    assert m.var("int_x2").unit == "s" and m.var("x1").unit == "m"   # "" + " s", stripped
    assert m.input_names == ["u"] and m.var("u").unit == "N"
    assert m.param_names == ["a"] and m.var("a").domain == "positive" and m.var("a").doc == "rate"
    assert _f(m, [7.0, 1.5, -2.0], {"a": 4.0}, [0.5]) == pytest.approx([-2.0, -2.0, -5.5])
    y = np.array(m.h([7.0, 1.5, -2.0], [0.5], m.param_values({"a": 4.0}))).ravel()
    assert m.output_names == ["y"] and y == pytest.approx([1.5 - 4.0])
    m = R.augment_integral_model(m0, "x1", "z", "named")
    assert m.name == "named" and m.state_names == ["z", "x1", "x2"] and m.var("z").unit == "m s"
    assert _f(m, [0.0, 1.5, -2.0], None, [0.0]) == pytest.approx([1.5, -2.0, -4.5])
    assert "integral state z_dot = x1" in m.description


def test_integral_model_without_outputs_or_inputs():
    m0 = Model("free", description="a free integrator")
    m0.set_dynamics(x=m0.state("x") * 0 + 1.0)
    m = R.augment_integral_model(m0, "x")
    assert m.output_names == [] and _f(m, [0.0, 2.0]) == pytest.approx([2.0, 1.0])


def test_integral_model_refusals_name_the_parameter():
    m0 = R.build("nomoto")
    with pytest.raises(ParameterError, match=r"'state'.*not a state of model 'nomoto'.*r"):
        R.augment_integral_model(m0, "psi")
    with pytest.raises(ParameterError, match=r"'name'.*clashes with the variable 'K'.*name="):
        R.augment_integral_model(m0, "r", "K")
    m1 = Model("m1", description="")
    m1.set_dynamics(x=m1.state("x") * 0)
    m1.param("int_x", 1.0)
    with pytest.raises(ParameterError, match=r"the default name \(int_<state>\)"):
        R.augment_integral_model(m1, "x")


def test_cross_track_integral_entry_is_z_dot_y_e():
    m = R.build("cross-track-integral")
    assert m.name == "ship_cross_track_integral" and m.state_names == ["z", "y_e", "psi", "r"]
    assert _f(m, [0.0, 12.0, 0.1, 0.01], {"chi_p": 0.0}, [0.05]) == pytest.approx(
        [12.0, 10.0 * math.sin(0.1), 0.01, (0.1 * 0.05 - 0.01) / 22.0], rel=1e-13)


# -- names, entries, registration ---------------------------------------------------------------

def test_names_are_in_registration_order_and_lazy_ones_only_once_they_import(tank):
    n = R.names()
    assert n[:7] == ["nomoto", "path-following", "cross-track", "cross-track-integral",
                     "kinematics-6dof", "heading-pd", "ship-los-loop"]
    assert n.index("aerosonde") < n.index("vehicle") < n.index("vehicle-bias") < n.index("ins")
    assert n[-1] == "tank-t"
    R.register("not-yet-t", None, "later", lazy="gnc_sym.models.no_such_module_t:make")
    R.register("no-fn-t", None, "later", lazy="gnc_sym.models.ship:no_such_factory")
    try:
        assert "not-yet-t" not in R.names() and "no-fn-t" not in R.names()
        with pytest.raises(ParameterError, match=r"'model'.*must be one of nomoto, path-following"
                                                 r".* \(its module gnc_sym.models.no_such_modul"):
            R.entry("not-yet-t")
        R.register("lazy-t", None, "the Nomoto ship, lazily", lazy="gnc_sym.models.ship:nomoto")
        assert "lazy-t" in R.names() and R.build("lazy-t").state_names == ["r"]
    finally:
        for k in ("not-yet-t", "no-fn-t", "lazy-t"):
            R.unregister(k)
    with pytest.raises(ParameterError, match=r"'model'.*must be one of") as e:
        R.entry("bogus-t")
    assert "its module" not in str(e.value)


def test_register_refuses_a_default_point_it_cannot_use(tank):
    with pytest.raises(ParameterError, match="'default_point'"):
        R.register("x-t", R.heading_pd_loop, "d", default_point="trim")       # no trim
    with pytest.raises(ParameterError, match="'default_point'"):
        R.register("x-t", R.heading_pd_loop, "d", trim=R.entry(tank).trim, default_point="zeros")
    assert "x-t" not in R.names()
    e = R.register("x-t", R.heading_pd_loop, "d", trim=R.entry(tank).trim, default_point="trim")
    try:
        assert e.default_point == "trim" and R.entry("x-t") is e and e.fixed == {}
    finally:
        R.unregister("x-t")
    R.unregister("x-t")                        # twice: no error


def test_build_is_once_per_process_and_register_replaces_the_built_model(tank):
    m = R.build(tank)
    assert R.build(tank) is m
    R.register(tank, lambda: R.heading_pd_loop(), "replaced")
    m2 = R.build(tank)
    assert m2 is not m and m2.state_names == ["psi", "r"]
    R.unregister(tank)
    assert tank not in R.names()


def test_describe_is_the_json_of_the_entry(tank):
    d = R.describe(tank)
    assert d == {
        "name": "tank-t", "kind": "model", "model": "tank", "description": "a draining tank",
        "source": "by hand", "states": [{"name": "h", "unit": "m"}],
        "inputs": [{"name": "q_in", "unit": "m/s"}], "outputs": ["level"],
        "params": [{"name": "a", "default": 0.5, "unit": "1/s", "domain": "positive"}],
        "trim": {"description": "steady level", "free": ["h"], "residuals": ["h"], "params": []},
        "fixed_in_symbolic": {"a": 0.5}, "default_point": "zero"}
    assert type(d["params"][0]["default"]) is float
    a = R.describe("aerosonde")["trim"]
    assert a["params"] == [{"name": "Va", "default": 35.0, "unit": "m/s", "domain": "positive",
                            "doc": "trim airspeed"}]
    assert R.describe("kinematics-6dof")["trim"] is None
    hp = R.describe("heading-pd")
    assert hp["kind"] == "closed loop" and hp["fixed_in_symbolic"] == {"psi_d": 0.0,
                                                                       "delta_max": DMAX}
    assert R._num(None) is None and R._num(np.float32(0.5)) == 0.5


# -- trims and points ---------------------------------------------------------------------------

def test_generic_trim_holds_the_at_values_and_guesses_the_free_ones(tank):
    x, u = R.solve_trim(tank, at={"q_in": 0.3})
    assert x == pytest.approx([0.6], rel=1e-12) and u == pytest.approx([0.3])      # q_in / a
    x, u = R.solve_trim(tank, p={"a": 0.25}, at={"q_in": 0.3, "h": 5.0})          # h: a guess
    assert x == pytest.approx([1.2], rel=1e-12)
    assert x.dtype == float and u.dtype == float


def test_trims_of_the_ship_entries_by_hand():
    x, u = R.solve_trim("cross-track", p={"chi_p": 0.3})
    assert x == pytest.approx([0.0, 0.3, 0.0], abs=1e-12) and u == pytest.approx([0.0], abs=1e-12)
    x, u = R.solve_trim("heading-pd", p={"psi_d": -0.4})      # its guess psi = psi_d
    assert x == pytest.approx([-0.4, 0.0], abs=1e-12)
    x, _ = R.solve_trim("ship-los-loop", p={"chi_p": 0.7})
    assert x == pytest.approx([0.0, 0.7, 0.0], abs=1e-9)


def test_trim_refusals_name_the_parameter(tank):
    with pytest.raises(ParameterError, match=r"'trim'.*'kinematics-6dof' defines no trim"):
        R.solve_trim("kinematics-6dof")
    with pytest.raises(ParameterError, match=r"'psi'.*may only hold h fixed"):
        R.solve_trim("aerosonde", at={"psi": 0.1, "h": 50.0})
    with pytest.raises(ParameterError, match=r"^parameter 'phi'"):  # the first one refused
        R.solve_trim("aerosonde", at={"phi": 0.1, "h": 50.0, "psi": 0.2})
    with pytest.raises(ParameterError, match="'Va'"):
        R.solve_trim("aerosonde", tparams={"Va": -3.0})
    R.register("at-none-t", R.entry(tank).factory, "t",
               trim=R.TrimSpec("d", free=["h"], residuals=["h"], at=[]))
    try:
        with pytest.raises(ParameterError, match=r"'q_in'.*may only hold nothing fixed"):
            R.solve_trim("at-none-t", at={"q_in": 1.0})
    finally:
        R.unregister("at-none-t")


def test_the_point_is_the_trim_only_when_asked_or_by_default(tank):
    x, u = R._point(tank, {"q_in": 0.2}, None, True, None)
    assert x == pytest.approx([0.4])                                # the trim
    x, u = R._point(tank, {"q_in": 0.2, "h": 3.0}, None, False, None)
    assert x == pytest.approx([3.0]) and u == pytest.approx([0.2])   # the point given
    x, u = R._point(tank, None, None, False, None)
    assert x == pytest.approx([0.0]) and u == pytest.approx([0.0])   # zero
    with pytest.raises(ParameterError, match=r"'Va'.*trim parameter"):
        R._point(tank, None, None, False, {"Va": 30.0, "Vb": 1.0})
    lin = R.linearise(tank, at={"q_in": 0.2, "h": 1.0})
    assert float(lin["A"][0, 0]) == pytest.approx(-0.5)


def test_linearise_holds_the_fixed_parameters_unless_given(tank):
    lin = R.linearise(tank, trim=True, at={"q_in": 0.3}, symbolic=True)
    assert str(lin["A"][0, 0]) == "-1/2" and lin["x0"]["h"] == pytest.approx(0.6)
    lin = R.linearise(tank, trim=True, at={"q_in": 0.3}, p={"a": 0.25}, symbolic=True)
    assert str(lin["A"][0, 0]) == "-1/4" and lin["x0"]["h"] == pytest.approx(1.2)
    res = R.check(tank, {"A": "[[-a]]", "C": "[[2]]"}, at={"q_in": 0.3})
    assert res["check"]["equal"] is True
    res = R.check(tank, {"A": "[[-2*a]]"}, at={"q_in": 0.3})
    assert res["check"]["equal"] is False


def test_the_uav_trim_holds_h_and_flies_level_at_va():
    x, u = R.solve_trim("aerosonde", tparams={"Va": 30.0}, at={"h": 50.0})
    s = dict(zip(R.build("aerosonde").state_names, x))
    assert s["h"] == 50.0 and math.hypot(s["u"], s["v"], s["w"]) == pytest.approx(30.0, rel=1e-12)
    assert s["theta"] == pytest.approx(math.atan2(s["w"], s["u"]), abs=1e-12)   # level: gamma = 0
    assert dict(zip(R.build("aerosonde").state_names, R.solve_trim("aerosonde")[0]))["h"] == 100.0
    assert dict(zip(R.build("aerosonde").state_names,
                    R.solve_trim("aerosonde")[0]))["u"] > 34.0                # Va = 35 by default


def test_the_parameters_held_in_the_symbolic_view_by_entry():
    want = {"cross-track": {"chi_p": 0.0}, "cross-track-integral": {"chi_p": 0.0},
            "heading-pd": {"psi_d": 0.0, "delta_max": DMAX},
            "ship-los-loop": {"chi_p": 0.0, "delta_max": DMAX}}
    for name in ("nomoto", "path-following", "kinematics-6dof", "vehicle", "ins", "aerosonde",
                 *want):
        assert R.entry(name).fixed == want.get(name, {}), name
    # the path-fixed frame chi_p = 0: A of the cross-track model at zero is the exam's 1c
    A = R.linearise("cross-track", symbolic=True)["A"]
    assert sorted(s.name for s in A.free_symbols) == ["T", "U"]           # chi_p is a number
    v = {s: {"U": 7.0, "T": 4.0}[s.name] for s in A.free_symbols}
    assert np.array(A.subs(v), dtype=float) == pytest.approx(
        np.array([[0, 7.0, 0], [0, 0, 1], [0, 0, -0.25]]), abs=1e-15)


def test_check_is_at_the_point_given_not_at_the_trim_by_default():
    # at psi = 0.5 the cross-track row is U cos(psi - chi_p) = U cos(0.5); at the trim (psi = 0)
    # it would be U
    given = {"A": "[[0, U*cos(0.5), 0], [0, 0, 1], [0, 0, -1/T]]"}
    assert R.check("cross-track", given, at={"psi": 0.5})["check"]["equal"] is True
    assert R.check("cross-track", given, at={"psi": 0.5}, trim=True)["check"]["equal"] is False


def test_the_vehicle_bias_entry_has_the_bias_states_of_exam_3d():
    """vehicle-bias: x = [p, v, b] with b_dot = v2 and z2 = R^T (v_dot^n - g^n) + b (exam P3 3d);
    at rest and level (v = 0, tau = 0, Theta = 0) z2 = b - g^n, worked by hand."""
    plain, biased = R.build("vehicle"), R.build("vehicle-bias")
    assert plain.state_names == ["x", "y", "z", "u", "v", "w"]
    assert biased.state_names == plain.state_names + ["b_x", "b_y", "b_z"]
    x = dict.fromkeys(biased.state_names, 0.0)
    x.update(b_x=0.1, b_y=-0.2, b_z=0.3)
    u = dict.fromkeys(biased.input_names, 0.0)
    u.update(g_D=9.81, v2_x=1.0, v2_y=2.0, v2_z=3.0)
    xv = np.array([x[n] for n in biased.state_names])
    uv = np.array([u[n] for n in biased.input_names])
    pv = biased.param_values()
    xdot = dict(zip(biased.state_names, np.array(biased.f(xv, uv, pv)).ravel()))
    assert [xdot[n] for n in ("b_x", "b_y", "b_z")] == [1.0, 2.0, 3.0]
    y = dict(zip(biased.output_names, np.array(biased.h(xv, uv, pv)).ravel()))
    assert [y[n] for n in ("z2_x", "z2_y", "z2_z")] == pytest.approx([0.1, -0.2, 0.3 - 9.81],
                                                                     abs=1e-15)
