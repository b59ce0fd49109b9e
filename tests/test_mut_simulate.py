"""gnc_sym.simulate: named steps, results by name and argument rules, against references written
here (a numpy RK4 loop typed again, exact rational sums, hand-counted sizes) -- the survivors of
its mutation session (docs/testing.md) turned into tests.
"""
import math

import casadi as ca
import numpy as np
import pytest

from gnc_sym import codegen
from gnc_sym import simulate as sim
from gnc_sym.errors import ModelError, ParameterError, SimulationError
from gnc_sym.io import read_csv
from gnc_sym.model import Model, interconnect

BACKENDS = ["vm", pytest.param("c", marks=pytest.mark.skipif(codegen.find_compiler() is None,
                                                             reason="needs a C compiler"))]


def rk4_np(f, x, h):
    """Butcher's classical RK4 tableau, typed again in numpy (not imported)."""
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + h * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0


def mass_spring():
    """x' = v, v' = (F - k x - c v) / m; output the spring force k x and the power F v."""
    m = Model("msd")
    x = m.state("x", "m")
    v = m.state("v", "m/s")
    F = m.input("F", "N")
    k = m.param("k", 4.0, "N/m", "positive")
    c = m.param("c", 0.5, "N s/m", "nonnegative")
    ms = m.param("m", 2.0, "kg", "positive")
    m.set_dynamics(x=v, v=(F - k * x - c * v) / ms)
    m.output("f_spring", k * x, "N")
    m.output("power", F * v, "W")
    return m


def msd_ref(x0, F, N, h, k=4.0, c=0.5, m=2.0):
    X, Y = [np.array(x0, float)], []
    for j in range(N):
        xk = X[-1]
        Y.append([k * xk[0], F[j] * xk[1]])
        X.append(rk4_np(lambda s: np.array([s[1], (F[j] - k * s[0] - c * s[1]) / m]), xk, h))
    return np.array(X), np.array(Y)


# ------------------------------------------------------------------------------ named runs
@pytest.mark.parametrize("backend", BACKENDS)
def test_named_run_equals_a_numpy_rk4_loop_with_inputs_outputs_and_params(backend, private_cache):
    h, N = 0.05, 40
    F = np.sin(0.3 * np.arange(N))
    step = mass_spring().step(h)
    r = sim.simulate(step, {"x": 1.0, "v": -0.5}, N, params={"k": 3.0}, inputs={"F": F},
                     backend=backend)
    X, Y = msd_ref([1.0, -0.5], F, N, h, k=3.0)
    np.testing.assert_allclose(r.x, X, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(r["x"], X[:, 0], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(r["v"], X[:, 1], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(r["f_spring"], Y[:, 0], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(r["power"], Y[:, 1], rtol=1e-13, atol=1e-15)
    np.testing.assert_array_equal(r["F"], F)
    assert r.backend == backend and r.dt == h and r.h == h
    np.testing.assert_allclose(r.t, h * np.arange(N + 1), rtol=1e-15)
    assert r.params == {"k": 3.0, "c": 0.5, "m": 2.0}
    assert r.units == {"x": "m", "v": "m/s", "F": "N", "f_spring": "N", "power": "W"}
    assert r.final() == pytest.approx({"x": X[-1, 0], "v": X[-1, 1]}, rel=1e-13)
    d = r.as_dict()
    assert list(d)[:3] == ["t", "x", "v"]
    np.testing.assert_allclose(d["v"], X[:, 1], rtol=1e-13, atol=1e-15)
    with pytest.raises(KeyError, match="no state or output named 'y'.*states: x, v"):
        r["y"]


def test_named_inputs_by_array_and_the_refusals_name_the_input():
    h, N = 0.1, 5
    step = mass_spring().step(h)
    F = np.linspace(0.0, 1.0, N)
    a = sim.simulate(step, {"x": 0.0, "v": 0.0}, N, inputs=F[:, None], backend="vm")
    X, _ = msd_ref([0.0, 0.0], F, N, h)
    np.testing.assert_allclose(a.x, X, rtol=1e-13, atol=1e-15)
    x0 = {"x": 0.0, "v": 0.0}
    for inputs, rule in ((None, "required: the step has inputs \\['F'\\]"),
                         ({"G": F}, "'G' is not an input \\(inputs: F\\)"),
                         ({}, "no values for input 'F'"),
                         ({"F": F[:-1]}, "input 'F' needs 5 values"),
                         (np.zeros((N, 2)), "must have shape \\(5, 1\\)"),
                         # smaller shapes too (a tuple order `>` would let them through)
                         (np.zeros((N - 1, 1)), "must have shape \\(5, 1\\)"),
                         (F, "must have shape \\(5, 1\\)")):
        with pytest.raises(ParameterError, match=rule):
            sim.simulate(step, x0, N, inputs=inputs, backend="vm")
    with pytest.raises(ModelError, match="no value for state 'v'"):
        sim.simulate(step, {"x": 0.0}, N, inputs={"F": F}, backend="vm")
    b = sim.simulate(step, {"x": 0.5}, N, inputs={"F": F}, backend="vm", fill=0.0)
    assert b.x[0].tolist() == [0.5, 0.0]


def test_a_model_without_inputs_needs_none_and_refuses_some():
    m = Model("decay")
    x = m.state("x")
    a = m.param("a", 0.5, domain="positive")
    m.set_dynamics(x=-a * x)
    step = m.step(0.2)
    r = sim.simulate(step, {"x": 1.0}, 3, backend="vm")
    X = [1.0]
    for _ in range(3):
        X.append(float(rk4_np(lambda s: -0.5 * s, np.array([X[-1]]), 0.2)[0]))
    np.testing.assert_allclose(r["x"], X, rtol=1e-14)
    with pytest.raises(ParameterError, match="'F' is not an input \\(inputs: none\\)"):
        sim.simulate(step, {"x": 1.0}, 3, inputs={"F": [1, 2, 3]}, backend="vm")


def test_step_call_and_autonomous_step_by_name():
    step = mass_spring().step(0.1)
    out = step({"x": 1.0, "v": 2.0}, {"F": 3.0}, params={"c": 0.0})
    xn = rk4_np(lambda s: np.array([s[1], (3.0 - 4.0 * s[0]) / 2.0]), np.array([1.0, 2.0]), 0.1)
    assert out["x_next"] == pytest.approx({"x": xn[0], "v": xn[1]}, rel=1e-14)
    assert out["f_spring"] == pytest.approx(4.0) and out["power"] == pytest.approx(6.0)
    # no input given: it is zero
    out0 = step({"x": 1.0, "v": 2.0})
    assert out0["power"] == 0.0
    with pytest.raises(ModelError, match="has inputs \\['F'\\]"):
        step.autonomous()
    m = Model("free")
    x = m.state("x")
    m.param("a", 2.0)
    m.set_dynamics(x=m.sym("a") * x)
    f = m.step(0.1).autonomous()
    assert f.name_in() == ["x", "p"] and f.name_out() == ["x_next", "y"]
    assert float(f(1.0, 2.0)[0]) == pytest.approx(rk4_np(lambda s: 2.0 * s, 1.0, 0.1), rel=1e-14)


def test_update_then_held_signal_then_rk4_as_by_hand():
    """Plant x' = -x + u; controller u = -k (x - z) with z a sampled state (update z+ = z + 1,
    zero dynamics). Held u: the control of x+ over the whole step; unheld: in every stage."""
    plant = Model("plant")
    x = plant.state("x")
    u = plant.input("u")
    plant.set_dynamics(x=-x + u)
    ctrl = Model("ctrl")
    z = ctrl.state("z")
    xm = ctrl.input("x")
    k = ctrl.param("k", 2.0)
    ctrl.set_dynamics(z=0 * z)
    ctrl.set_update(z=z + 1.0)
    ctrl.output("u", -k * (xm - z))
    loop = interconnect([plant, ctrl], name="loop")
    h, N = 0.1, 6
    held = sim.simulate(loop.step(h, hold=["u"]), {"x": 0.3, "z": 0.0}, N, backend="vm")
    free = sim.simulate(loop.step(h), {"x": 0.3, "z": 0.0}, N, backend="vm")
    xh, xf, zz = [0.3], [0.3], 0.0
    uh = []
    for _ in range(N):
        zz += 1.0
        uk = -2.0 * (xh[-1] - zz)
        uh.append(uk)
        xh.append(float(rk4_np(lambda s: -s + uk, np.array(xh[-1]), h)))
        xf.append(float(rk4_np(lambda s, zz=zz: -s - 2.0 * (s - zz), np.array(xf[-1]), h)))
    np.testing.assert_allclose(held["x"], xh, rtol=1e-14)
    np.testing.assert_allclose(held["z"], np.arange(N + 1.0), rtol=0, atol=0)
    np.testing.assert_allclose(held["u"], uh, rtol=1e-14)
    np.testing.assert_allclose(free["x"], xf, rtol=1e-14)
    assert abs(held["x"][-1] - free["x"][-1]) > 1e-4
    with pytest.raises(ModelError, match="cannot hold 'w'.*signals: x, u"):
        loop.step(h, hold=["w"])


# ------------------------------------------------------------------------------ bare Functions
def test_closed_loop_step_with_parameters_everywhere_equals_the_hand_loop():
    """f = -a x + u, kappa = -k x, update x+ = x + b: p = [a, k, b] shared by all three."""
    x, u, p = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("p", 3)
    f = ca.Function("f", [x, u, p], [-p[0] * x + u], ["x", "u", "p"], ["xdot"])
    kap = ca.Function("kap", [x, p], [-p[1] * x])
    upd = ca.Function("upd", [x, p], [x + p[2]])
    step = sim.closed_loop_step(f, kap, 0.1, update=upd)
    assert step.name_in() == ["x", "p"] and step.name_out() == ["x_next", "u"]
    xn, un = step(1.0, [0.5, 2.0, 0.25])
    xp = 1.25
    assert float(un) == pytest.approx(-2.5, rel=1e-15)
    ref = rk4_np(lambda s: -0.5 * s - 2.5, np.array(xp), 0.1)
    assert float(xn) == pytest.approx(float(ref), rel=1e-14)
    # without parameters: plant (x, u), controller (x)
    f2 = ca.Function("f2", [x, u], [u])
    k2 = ca.Function("k2", [x], [-x])
    s2 = sim.closed_loop_step(f2, k2, 0.5)
    assert float(s2(2.0, ca.DM(0, 1))[0]) == pytest.approx(2.0 + 0.5 * -2.0)
    with pytest.raises(ValueError, match="controller k3 must have 1 or 2 inputs, has 3"):
        sim.closed_loop_step(f2, ca.Function("k3", [x, u, p], [x]), 0.5)
    with pytest.raises(ValueError, match="parameter shapes differ"):
        sim.closed_loop_step(f, ca.Function("k4", [x, ca.SX.sym("q", 2)], [x]), 0.5)
    with pytest.raises(ValueError, match="does not match plant input"):
        sim.closed_loop_step(f, ca.Function("k5", [x, p], [ca.vertcat(x, x)]), 0.5)


def test_run_bytes_per_step_counts_outputs_and_the_input_by_hand():
    x, u, p = ca.SX.sym("x", 3), ca.SX.sym("u", 2), ca.SX.sym("p", 4)
    f = ca.Function("f", [x, u, p], [x, ca.vertcat(u, u[0])])  # 3 + 3 outputs, 2 inputs
    assert sim.run_bytes_per_step(f) == 3 * 8 * (3 + 3 + 2)
    g = ca.Function("g", [x], [x])
    assert sim.run_bytes_per_step(g) == 3 * 8 * 3
    f2 = ca.Function("f2", [x, u], [x])                       # (x, u): u counts too
    assert sim.run_bytes_per_step(f2) == 3 * 8 * (3 + 2)
    e = ca.Function("e", [ca.SX(0, 1)], [ca.SX(0, 1)])
    assert sim.run_bytes_per_step(e) == 3 * 8


@pytest.mark.parametrize("N", [0, -1, 1.5, True, "3"])
def test_N_must_be_an_integer_of_at_least_one(N):
    x = ca.SX.sym("x")
    f = ca.Function("f", [x], [x])
    with pytest.raises(ParameterError, match="parameter 'N': must be an integer >= 1"):
        sim.simulate(f, [1.0], N, backend="vm")


def test_one_step_is_allowed_and_default_names_and_times_are_indices():
    x = ca.SX.sym("s", 2)
    f = ca.Function("f", [x], [2 * x], ["s"], ["x_next"])
    r = sim.simulate(f, [1.0, 3.0], 1, backend="vm")
    assert r.names == ["s[0]", "s[1]"] and r.t.tolist() == [0.0, 1.0] and r.dt is None
    assert r.x.tolist() == [[1.0, 3.0], [2.0, 6.0]]
    y = ca.SX.sym("y")
    r1 = sim.simulate(ca.Function("g", [y], [y + 1], ["y"], ["x_next"]), [0.0], 2, backend="vm",
                      h=0.5)
    assert r1.names == ["y"] and r1.t.tolist() == [0.0, 0.5, 1.0]
    with pytest.raises(ParameterError, match="parameter 'state_names': must have 2 names"):
        sim.simulate(f, [1.0, 3.0], 1, backend="vm", state_names=["a"])
    with pytest.raises(ParameterError, match="parameter 'h'.*not both"):
        sim.simulate(f, [1.0, 3.0], 1, backend="vm", h=0.1, dt=0.1)
    with pytest.raises(ParameterError, match="parameter 'fill'"):
        sim.simulate(f, [1.0, 3.0], 1, backend="vm", fill=0.0)
    with pytest.raises(ParameterError, match="parameter 'backend'"):
        sim.simulate(f, [1.0, 3.0], 1, backend="C")


def test_csv_header_carries_the_units_by_name(tmp_path):
    step = mass_spring().step(0.1)
    r = sim.simulate(step, {"x": 1.0, "v": 0.0}, 3, inputs={"F": np.zeros(3)}, backend="vm")
    path = r.to_csv(tmp_path / "r.csv")
    head = path.read_text().splitlines()[0]
    assert head == "t [s],x [m],v [m/s]"
    back, units = read_csv(path)
    np.testing.assert_array_equal(back["x"], r["x"])
    assert units["v"] == "m/s"
    x = ca.SX.sym("q")
    bare = sim.simulate(ca.Function("g", [x], [x], ["q"], ["x_next"]), [1.0], 2, backend="vm")
    p2 = bare.to_csv(tmp_path / "b.csv")
    assert p2.read_text().splitlines()[0] == "t,q"


@pytest.mark.parametrize("backend", BACKENDS)
def test_named_monte_carlo_runs_by_name_equal_the_hand_loop(backend, private_cache):
    m = Model("decay")
    x = m.state("x")
    a = m.param("a", 0.5, domain="positive")
    b = m.param("b", 1.0)
    m.set_dynamics(x=-a * x + b)
    step = m.step(0.25)
    res = sim.monte_carlo(step, {"x": 2.0}, 4, {"a": [0.5, 1.0, 2.0]}, backend=backend,
                          store=["x"], openmp=False)
    for j, aj in enumerate((0.5, 1.0, 2.0)):
        X = [2.0]
        for _ in range(4):
            X.append(float(rk4_np(lambda s: -aj * s + 1.0, np.array(X[-1]), 0.25)))
        np.testing.assert_allclose(res.trajectories["x"][j], X, rtol=1e-14)
        assert res.final[j, 0] == pytest.approx(X[-1], rel=1e-14)
    assert res.params["a"].tolist() == [0.5, 1.0, 2.0] and res.params["b"].tolist() == [1.0] * 3
    np.testing.assert_array_equal(res.final_dict()["x"], res.final[:, 0])
    with pytest.raises(ParameterError, match="parameter 'a': must be > 0"):
        sim.monte_carlo(step, {"x": 2.0}, 4, {"a": [0.5, -1.0]}, backend=backend)
    with pytest.raises(ModelError, match="differ in length"):
        sim.monte_carlo(step, {"x": 2.0}, 4, {"a": [0.5, 1.0], "b": [1.0, 2.0, 3.0]},
                        backend=backend)
    # one parameter set, three initial states: the set is repeated
    r3 = sim.monte_carlo(step, {"x": [0.0, 1.0, 2.0]}, 1, {}, backend=backend)
    ref = [float(rk4_np(lambda s: -0.5 * s + 1.0, np.array(v), 0.25)) for v in (0.0, 1.0, 2.0)]
    np.testing.assert_allclose(r3.final[:, 0], ref, rtol=1e-14)
    with pytest.raises(ModelError, match="2 initial states for 3 parameter sets"):
        sim.monte_carlo(step, {"x": [0.0, 1.0]}, 1, {"a": [0.5, 1.0, 2.0]}, backend=backend)


@pytest.mark.parametrize("backend", BACKENDS)
def test_monte_carlo_names_the_run_that_ends_non_finite(backend, private_cache):
    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    f = ca.Function("blow", [x, p], [x / p], ["x", "p"], ["x_next"])
    with pytest.raises(SimulationError, match="Monte Carlo run 1 \\(of 3\\).*state\\(s\\) x"):
        sim.monte_carlo(f, [1.0], 2, [[1.0], [0.0], [2.0]], backend=backend, state_names=["x"])
    r = sim.monte_carlo(f, [1.0], 2, [[1.0], [0.0], [2.0]], backend=backend, check_finite=False)
    assert r.final[0, 0] == 1.0 and math.isinf(r.final[1, 0]) and r.final[2, 0] == 0.25


@pytest.mark.skipif(codegen.find_compiler() is None, reason="needs a C compiler")
def test_monte_carlo_stored_outputs_have_their_shapes_and_values(private_cache):
    """x+ = p x; outputs a = x, b = 2 x (scalars) and v = [x, p] during each step."""
    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    f = ca.Function("gm", [x, p], [p * x, x, 2 * x, ca.vertcat(x, p)], ["x", "p"],
                    ["x_next", "a", "b", "v"])
    P = np.array([[0.5], [2.0]])
    r = sim.monte_carlo(f, [1.0], 3, P, store_outputs=["b", "v", "a"], openmp=False)
    xs = np.array([[1.0, 0.5, 0.25], [1.0, 2.0, 4.0]])     # x during steps 0, 1, 2
    assert r.outputs["a"].shape == (2, 3) and r.outputs["b"].shape == (2, 3)
    np.testing.assert_array_equal(r.outputs["a"], xs)
    np.testing.assert_array_equal(r.outputs["b"], 2 * xs)
    assert r.outputs["v"].shape == (2, 3, 2)
    np.testing.assert_array_equal(r.outputs["v"][:, :, 0], xs)
    np.testing.assert_array_equal(r.outputs["v"][:, :, 1], [[0.5] * 3, [2.0] * 3])
    np.testing.assert_array_equal(r.final[:, 0], [0.125, 8.0])
    with pytest.raises(ParameterError, match="parameter 'store_outputs'.*outputs: a, b, v"):
        sim.monte_carlo(f, [1.0], 3, P, store_outputs=["c"])
    with pytest.raises(ParameterError, match="parameter 'store'.*states: x"):
        sim.monte_carlo(f, [1.0], 3, P, store=["y"])


def test_driver_with_metrics_refuses_a_step_without_parameters():
    x = ca.SX.sym("x")
    f = ca.Function("only_x", [x], [x])
    out = ca.Function("m", [x, ca.SX.sym("p")], [x])
    with pytest.raises(ValueError, match="only_x: metrics need a step \\(x, p\\) -> x_next"):
        sim._driver_source(f, "pfx", out=out)
    g = ca.Function("xp", [x, ca.SX.sym("p")], [x])
    text = sim._driver_source(g, "pfx", out=out)
    assert "arg[1] = a1 ? a1 + j * r1 : 0;" in text      # the metrics read run j's parameters


@pytest.mark.skipif(codegen.find_compiler() is None, reason="needs a C compiler")
def test_monte_carlo_of_an_x_u_step_takes_the_runs_from_x0(private_cache):
    """x+ = x + u for two states, three runs from their own x0, the inputs shared."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 2)
    f = ca.Function("xu", [x, u], [x + u], ["x", "u"], ["x_next"])
    X0 = np.array([[0.0, 1.0], [2.0, 3.0], [4.0, 5.0]])
    U = np.array([[1.0, 10.0], [2.0, 20.0]])
    r = sim.monte_carlo(f, X0, 2, None, inputs=U, openmp=False)
    np.testing.assert_array_equal(r.final, X0 + [3.0, 30.0])
    r1 = sim.monte_carlo(f, [0.0, 1.0], 2, None, inputs=U, openmp=False)     # one run
    np.testing.assert_array_equal(r1.final, [[3.0, 31.0]])


@pytest.mark.skipif(codegen.find_compiler() is None, reason="needs a C compiler")
def test_stored_output_of_a_twelve_state_step_in_c(private_cache):
    """The driver's output buffer for 12 states and one output (a = sum x, during the step)."""
    x, p = ca.SX.sym("x", 12), ca.SX.sym("p")
    f = ca.Function("big", [x, p], [p * x, ca.sum1(x)], ["x", "p"], ["x_next", "a"])
    r = sim.monte_carlo(f, np.arange(12.0), 3, [[0.5], [1.0]], store_outputs=["a"], openmp=False)
    assert r.backend == "c"
    np.testing.assert_allclose(r.outputs["a"], [[66.0, 33.0, 16.5], [66.0, 66.0, 66.0]])


@pytest.mark.skipif(codegen.find_compiler() is None, reason="needs a C compiler")
def test_named_monte_carlo_with_inputs_by_name_or_array(private_cache):
    h, N = 0.1, 8
    F = np.cos(0.5 * np.arange(N))
    step = mass_spring().step(h)
    for inputs in ({"F": F}, F[:, None]):
        r = sim.monte_carlo(step, {"x": 1.0, "v": 0.0}, N, {"k": [4.0, 9.0]}, inputs=inputs,
                            openmp=False)
        for j, k in enumerate((4.0, 9.0)):
            X, _ = msd_ref([1.0, 0.0], F, N, h, k=k)
            np.testing.assert_allclose(r.final[j], X[-1], rtol=1e-13)
    with pytest.raises(ParameterError, match="required: the step has inputs \\['F'\\]"):
        sim.monte_carlo(step, {"x": 1.0, "v": 0.0}, N, {})


@pytest.mark.skipif(codegen.find_compiler() is None, reason="needs a C compiler")
def test_compiled_run_of_a_step_without_inputs_by_its_defaults(private_cache):
    x = ca.SX.sym("x", 2)
    f = ca.Function("rot", [x], [ca.vertcat(-x[1], x[0])], ["x"], ["x_next"])   # 90 deg turn
    run = sim.compile_run(f)
    X, outs, bad = run.trajectory(4, [1.0, 0.0])
    assert X.tolist() == [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 0.0]]
    assert outs == [] and bad is None
    assert run.run(2, [1.0, 0.0]).tolist() == [[0.0, 1.0], [-1.0, 0.0]]
    XF, TR, TO = run.mc(2, 3, np.array([[1.0, 0.0], [0.0, 2.0]]))
    assert XF.tolist() == [[0.0, -1.0], [2.0, 0.0]] and TR is None and TO is None


def test_monte_carlo_params_must_be_one_row_per_run():
    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    f = ca.Function("sc", [x, p], [p * x])
    for bad in (2.0, [[1.0, 2.0]], np.zeros((0, 1))):
        with pytest.raises(ParameterError, match="parameter 'params': must have shape \\(M, 1\\)"):
            sim.monte_carlo(f, [1.0], 2, bad, backend="vm")
    r = sim.monte_carlo(f, [1.0], 2, [2.0, 3.0], backend="vm")        # (M,) for one parameter
    assert r.final[:, 0].tolist() == [4.0, 9.0]


def test_vm_run_names_the_earliest_non_finite_output():
    """Outputs a = 1/(x - 3) and b = 1/(x - 1) with x_k = k: b is infinite in step 1, a in 3."""
    x = ca.SX.sym("x")
    f = ca.Function("cnt", [x], [x + 1, 1 / (x - 3), 1 / (x - 1)], ["x"], ["x_next", "a", "b"])
    with pytest.raises(SimulationError, match="NaN/Inf in output 'b' during step 1 "
                                              "\\(t = 0.5 s\\)"):
        sim.simulate(f, [0.0], 6, backend="vm", h=0.5)
    g = ca.Function("cnt2", [x], [x + 1, 1 / (x - 1), 1 / (x - 3)], ["x"], ["x_next", "a", "b"])
    with pytest.raises(SimulationError, match="NaN/Inf in output 'a' during step 1 "
                                              "\\(t = 1 \\(steps\\)\\)"):
        sim.simulate(g, [0.0], 6, backend="vm")


def test_a_sparse_state_input_is_refused_by_its_name():
    s = ca.SX.sym("s", ca.Sparsity.diag(2))
    f = ca.Function("sp", [s], [2 * s], ["s"], ["x_next"])
    with pytest.raises(ValueError, match="state input 's' must be dense"):
        sim.simulate(f, [1.0, 2.0], 2, backend="vm")


@pytest.mark.skipif(codegen.find_compiler() is None, reason="needs a C compiler")
def test_monte_carlo_scalar_input_as_a_vector_or_a_column(private_cache):
    """x+ = p x + u with u_k = k + 1 shared by the runs."""
    x, u, p = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("p")
    f = ca.Function("xup", [x, u, p], [p * x + u], ["x", "u", "p"], ["x_next"])
    U = np.array([1.0, 2.0, 3.0])
    for inputs in (U, U[:, None]):
        r = sim.monte_carlo(f, [1.0], 3, [[1.0], [2.0]], inputs=inputs, openmp=False)
        # p = 1: 1 + 1 + 2 + 3 = 7; p = 2: ((2 + 1) * 2 + 2) * 2 + 3 = 19
        assert r.final[:, 0].tolist() == [7.0, 19.0]
    with pytest.raises(ParameterError, match="parameter 'inputs': must have shape \\(3, 1\\)"):
        sim.monte_carlo(f, [1.0], 3, [[1.0], [2.0]], inputs=np.ones(4), openmp=False)


@pytest.mark.skipif(codegen.find_compiler() is None, reason="needs a C compiler")
def test_monte_carlo_of_a_step_with_an_empty_input_needs_no_inputs(private_cache):
    """An (x, u, p) step whose u has no entries (a loop without free inputs): runs without
    ``inputs``; x+ = p x gives x_3 = p^3 x_0. One state more than the empty input: the rule
    must look at u's size, not at x's."""
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u", 0), ca.SX.sym("p")
    f = ca.Function("xp0", [x, u, p], [p * x], ["x", "u", "p"], ["x_next"])
    r = sim.monte_carlo(f, [1.0, -2.0], 3, [[2.0], [0.5]], openmp=False)
    assert r.final.tolist() == [[8.0, -16.0], [0.125, -0.25]]


@pytest.mark.skipif(codegen.find_compiler() is None, reason="needs a C compiler")
def test_a_vm_run_compiles_nothing_and_reports_no_cache_hit(private_cache):
    """backend="vm" runs the CasADi VM: nothing is compiled (the cache folder is unchanged) and
    last_compile_was_cache_hit() is None after it (its docstring), even right after a C run.
    x+ = p x: x_k = p^k."""
    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    f = ca.Function("vm_only", [x, p], [p * x], ["x", "p"], ["x_next"])
    assert sim.simulate(f, [1.0], 3, params=[2.0]).backend == "c"
    assert codegen.last_compile_was_cache_hit() is not None
    before = sorted(private_cache.rglob("*"))
    r = sim.simulate(f, [1.0], 3, params=[2.0], backend="vm")
    assert r.x[:, 0].tolist() == [1.0, 2.0, 4.0, 8.0] and r.backend == "vm"
    assert codegen.last_compile_was_cache_hit() is None
    sim.simulate(f, [1.0], 1, params=[2.0], backend="c")
    mc = sim.monte_carlo(f, [1.0], 3, [[2.0], [3.0]], backend="vm")
    assert mc.final[:, 0].tolist() == [8.0, 27.0] and mc.backend == "vm"
    assert codegen.last_compile_was_cache_hit() is None
    assert sorted(private_cache.rglob("*")) == before


# -- a third sample (seed 2) ----------------------------------------------------------------------

def test_rk4_step_names_both_shapes_when_xdot_and_x_differ():
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    f = ca.Function("f", [x, u], [x[:2] + u], ["x", "u"], ["xdot"])
    with pytest.raises(ValueError, match=r"^f: xdot has shape \(2, 1\) but x has \(3, 1\)$"):
        sim.rk4_step(f, 0.1)


def test_closed_loop_refuses_a_controller_whose_p_is_larger_than_the_plants():
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    p2, p3 = ca.SX.sym("p", 2), ca.SX.sym("p", 3)
    f = ca.Function("plant", [x, u, p2], [-p2[0] * x + u], ["x", "u", "p"], ["xdot"])
    k = ca.Function("ctrl", [x, p3], [-p3[0] * x], ["x", "p"], ["u"])
    with pytest.raises(ValueError, match=r"parameter shapes differ: \(2, 1\) vs \(3, 1\) \(ctrl\)"):
        sim.closed_loop_step(f, k, 0.1)


def test_a_per_step_input_that_is_a_row_is_refused():
    x, u = ca.SX.sym("x"), ca.SX.sym("u", 1, 2)
    f = ca.Function("rowin", [x, u], [x + u[0] + u[1]], ["x", "u"], ["x_next"])
    with pytest.raises(ValueError, match="per-step input 'u' must be a dense column"):
        sim.simulate(f, [0.0], 3, inputs=np.zeros((3, 2)), backend="vm")


@pytest.mark.skipif(codegen.find_compiler() is None, reason="needs a C compiler")
def test_compiled_run_stacks_the_step_outputs_beside_the_next_state(private_cache):
    """x_{k+1} = x_k / 2 with output y_k = 3 x_k: row k of run() is [x_{k+1}, y_k]."""
    x = ca.SX.sym("x")
    f = ca.Function("half", [x], [x / 2, 3 * x], ["x"], ["x_next", "y"])
    Y = sim.compile_run(f).run(3, [8.0])
    assert Y.tolist() == [[4.0, 24.0], [2.0, 12.0], [1.0, 6.0]]
