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


# -- the C driver's work arrays, under AddressSanitizer (a class: every size the driver gives) ----
#
# The driver declares the step's work arrays (arg, res, iw, w) and its state buffers on the stack
# with the sizes CasADi reports, clears them in loops and hands them to the step. A wrong size or
# loop bound (sz_arg for sz_res, the iw array sized by the result count, ...) writes or reads past
# an array only for a step whose sizes differ in that order, and then silently: no number changes.
# Here the driver is compiled into a small C program with -fsanitize=address,undefined for steps
# whose sizes differ in every order that matters, every array the caller passes allocated to its
# exact size, and run: any access past an array stops it. The numbers it prints are compared with
# CasADi's own evaluation of the step, called step by step here.

def _asan_compiler():
    cc = codegen.find_compiler()
    if cc is None:
        return None
    import subprocess
    import tempfile
    from pathlib import Path
    d = Path(tempfile.mkdtemp(prefix="gnc_asan_probe_"))
    (d / "t.c").write_text("int main(void) { return 0; }\n")
    ok = subprocess.run([cc[0], "-fsanitize=address,undefined", str(d / "t.c"), "-o",
                         str(d / "t")], capture_output=True).returncode == 0
    return cc[0] if ok else None


_ASAN_CC = _asan_compiler()
needs_asan = pytest.mark.skipif(_ASAN_CC is None, reason="needs a C compiler with ASan/UBSan")


def _asan_program(f, out, N, M, X0, A):
    """C text: the generated step (and metrics), the driver, and a main that runs <prefix>_traj
    on run 0 and <prefix>_mc on all M runs (storing every state and output, then storing none),
    every array malloc'ed to its exact size; prints each result array on one line."""
    prefix = f"gnc_{f.name()}"
    nin, nout, nx = f.n_in(), f.n_out(), f.nnz_in(0)
    nnz_in = [f.nnz_in(i) for i in range(nin)] + [0] * (3 - nin)
    nnz_out = [f.nnz_out(i) for i in range(nout)]
    ne = sum(nnz_out[1:])
    nm = out.nnz_out(0) if out is not None else 0

    def arr(name, values, ctype="double"):
        vals = ", ".join(repr(float(v)) if ctype == "double" else str(int(v)) for v in values)
        return (f"  {ctype}* {name} = malloc(sizeof({ctype}) * {len(values)});\n"
                f"  {{ const {ctype} v[] = {{{vals}}}; memcpy({name}, v, sizeof v); }}\n")

    def show(name, n):
        return (f'  printf("{name}"); for (k = 0; k < {n}; ++k) printf(" %.17g", (double){name}[k]);'
                ' printf("\\n");\n')

    c = "#include <stdio.h>\n#include <stdlib.h>\n#include <string.h>\nint main(void) {\n"
    c += f"  long long k, bad[2] = {{0, 0}};\n  int rc;\n"
    c += f"  double* X = malloc(sizeof(double) * {(N + 1) * nx});\n"
    c += "".join(f"  X[{i}] = {float(X0[0][i])!r};\n" for i in range(nx))
    c += arr("X0", np.ravel(X0))
    for i in (1, 2):
        c += arr(f"a{i}", np.ravel(A[i])) if nnz_in[i] else f"  double* a{i} = 0;\n"
    c += f"  double* O[{max(1, nout - 1)}] = {{0}};\n"
    c += "".join(f"  O[{i - 1}] = malloc(sizeof(double) * {N * nnz_out[i]});\n"
                 for i in range(1, nout) if nnz_out[i])
    c += (f"  rc = {prefix}_traj({N}, a1, {nnz_in[1]}, a2, {nnz_in[2]}, X, O, 1, bad);\n"
          '  printf("traj_rc %d\\n", rc);\n' + show("X", (N + 1) * nx))
    c += "".join(show(f"O[{i - 1}]", N * nnz_out[i]) for i in range(1, nout) if nnz_out[i])
    c += f"  double* XF = malloc(sizeof(double) * {M * nx});\n"
    c += arr("rows", list(range(nx - 1, -1, -1)), "long long")
    c += f"  double* TR = malloc(sizeof(double) * {M * (N + 1) * nx});\n"
    c += (arr("orows", list(range(ne - 1, -1, -1)), "long long") +
          f"  double* TO = malloc(sizeof(double) * {M * N * ne});\n") if ne else \
        "  long long* orows = 0;\n  double* TO = 0;\n"
    c += (f"  double* OUT = malloc(sizeof(double) * {M * nm});\n" if nm else
          "  double* OUT = 0;\n")
    c += f"  int* FLAG = malloc(sizeof(int) * {M});\n"
    mc = (f"{prefix}_mc({M}, {N}, X0, {nx}, a1, {nnz_in[1]}, {N * nnz_in[1]}, a2, {nnz_in[2]}, "
          f"{N * nnz_in[2]}, XF, ")
    c += (f"  rc = {mc}{nx}, rows, TR, {ne}, orows, TO, OUT, FLAG, 1);\n"
          '  printf("mc_rc %d\\n", rc);\n' + show("XF", M * nx) + show("TR", M * (N + 1) * nx)
          + (show("TO", M * N * ne) if ne else "") + (show("OUT", M * nm) if nm else "")
          + show("FLAG", M))
    c += (f"  rc = {mc}0, 0, 0, 0, 0, 0, OUT, FLAG, 1);\n"
          '  printf("mc0_rc %d\\n", rc);\n' + show("XF", M * nx) + "  return 0;\n}\n")
    return c


def _asan_run(f, tmp_path, out=None, N=3, M=2):
    """Compile and run the driver of ``f`` under ASan/UBSan; return (results by line name, the
    reference computed step by step with CasADi's own evaluation of ``f``)."""
    import subprocess
    f = sim._dense_step(f)
    prefix = f"gnc_{f.name()}"
    nin, nx = f.n_in(), f.nnz_in(0)
    rng = np.random.default_rng(5)
    X0 = rng.uniform(-1.0, 1.0, (M, nx))
    A = {i: rng.uniform(-1.0, 1.0, (M, N, f.nnz_in(i))) if i < nin else None for i in (1, 2)}
    cg = ca.CodeGenerator("step.c")   # CasADi prefixes its own helpers with the file's name
    cg.add(f)
    if out is not None:
        cg.add(out)
    cg.generate(str(tmp_path) + "/")
    src = (tmp_path / "step.c").read_text() + sim._driver_source(f, prefix, out) + \
        _asan_program(f, out, N, M, X0, A)
    (tmp_path / "run.c").write_text(src)
    exe = tmp_path / "run"
    cc = subprocess.run([_ASAN_CC, "-O0", "-g", "-fsanitize=address,undefined",
                         "-fno-sanitize-recover=all", "-fno-omit-frame-pointer",
                         str(tmp_path / "run.c"), "-o", str(exe), "-lm"],
                        capture_output=True, text=True)
    assert cc.returncode == 0, cc.stderr[-3000:]
    done = subprocess.run([str(exe)], capture_output=True, text=True,
                          env={"ASAN_OPTIONS": "detect_leaks=0", "PATH": "/usr/bin:/bin"})
    assert done.returncode == 0, done.stderr[-3000:]
    got = {}
    for line in done.stdout.splitlines():
        name, *vals = line.split()
        got.setdefault(name, []).append(np.array([float(v) for v in vals]))
    # the reference: CasADi's evaluation of f, one call per step
    ref = {"X": [], "O": [], "XF": [], "OUT": []}
    for j in range(M):
        x, xs, ys = X0[j], [X0[j]], []
        for k in range(N):
            args = [x] + [A[i][j, k] for i in range(1, nin)]
            res = [np.array(r, dtype=float).ravel(order="F") for r in f(*args)] \
                if f.n_out() > 1 else [np.array(f(*args), dtype=float).ravel(order="F")]
            x = res[0]
            xs.append(x)
            ys.append(np.concatenate(res[1:]) if len(res) > 1 else np.zeros(0))
        ref["X"].append(np.array(xs))
        ref["O"].append(np.array(ys))
        ref["XF"].append(x)
        if out is not None:
            ref["OUT"].append(np.array(out(x, A[nin - 1][j, 0]), dtype=float).ravel())
    return got, ref


def _check_asan_numbers(f, got, ref, N, M):
    nx = f.nnz_in(0)
    assert got["traj_rc"][0].tolist() == [0.0] and got["mc_rc"][0].tolist() == [0.0]
    np.testing.assert_allclose(got["X"][0].reshape(N + 1, nx), ref["X"][0], rtol=1e-14, atol=1e-15)
    outs = [f.nnz_out(i) for i in range(1, f.n_out()) if f.nnz_out(i)]
    off = 0
    for i, n in enumerate(outs):
        np.testing.assert_allclose(got[f"O[{i}]"][0].reshape(N, n) if f"O[{i}]" in got else None,
                                   ref["O"][0][:, off:off + n], rtol=1e-14, atol=1e-15)
        off += n
    for XF in got["XF"]:   # the storing loop and the one that stores nothing
        np.testing.assert_allclose(XF.reshape(M, nx), np.array(ref["XF"]), rtol=1e-14, atol=1e-15)
    TR = got["TR"][0].reshape(M, N + 1, nx)
    np.testing.assert_allclose(TR, np.array(ref["X"])[:, :, ::-1], rtol=1e-14, atol=1e-15)
    if "TO" in got:
        TO = got["TO"][0].reshape(M, N, -1)
        np.testing.assert_allclose(TO, np.array(ref["O"])[:, :, ::-1], rtol=1e-14, atol=1e-15)
    assert got["FLAG"][0].tolist() == [0.0] * M


def _tri_step():
    """MX: x (10) holds a lower-triangular 4-by-4 L by its nonzeros; x+ = nonzeros of Lᵀ / 2 and
    y = sum of x. The sparse transpose uses 4 integers of work (sz_iw 5 > sz_res, < sz_w), its
    result count is below its argument count, and an MX step is called through the driver's
    wrapper."""
    x = ca.MX.sym("x", 10)
    L = ca.MX(ca.Sparsity.lower(4), x)
    upper = [r + 4 * c for c in range(4) for r in range(c + 1)]   # Lᵀ's nonzeros, column-major
    xn = 0.5 * ca.vec(ca.densify(L.T))[upper]
    return ca.Function("tri", [x], [xn, ca.sum1(x)], ["x"], ["x_next", "s"])


def _asan_steps():
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("p", 2)
    xup = ca.Function("xup", [x, u, p], [ca.vertcat(p[0] * x[1] + u, -p[1] * x[0]), x[0] * u],
                      ["x", "u", "p"], ["x_next", "y"])        # sz_arg 3 > sz_res 2
    outs3 = ca.Function("outs3", [x], [ca.vertcat(x[1], -x[0]), x[0] + x[1], ca.vertcat(x[0], 2 * x[1])],
                        ["x"], ["x_next", "a", "b"])           # sz_arg 1 < sz_res 3
    return {"xup": xup, "outs3": outs3, "tri": _tri_step()}


@needs_asan
@pytest.mark.parametrize("name", ["xup", "outs3", "tri"])
def test_driver_stays_inside_its_arrays_under_asan_and_gives_casadis_numbers(name, tmp_path):
    f = _asan_steps()[name]
    if name == "tri":
        assert f.sz_iw() - 1 > f.sz_res() and f.sz_arg() > f.sz_res()   # the orders meant
    got, ref = _asan_run(f, tmp_path)
    _check_asan_numbers(sim._dense_step(f), got, ref, 3, 2)


@needs_asan
def test_driver_with_metrics_stays_inside_its_arrays_under_asan(tmp_path):
    """The sweep's metrics call after each run, out(x_N, p_j): a step (x, p) with four further
    outputs (sz_res 5 above the sz_arg 4 of the metrics, an MX call with its own work sizes)."""
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 2)
    f = ca.Function("xpm", [x, p], [ca.vertcat(p[0] * x[1], -p[1] * x[0]), x[0], x[1] * p[0],
                                    x[0] - p[1], ca.vertcat(x[1], p[0])],
                    ["x", "p"], ["x_next", "a", "b", "c", "d"])
    xm, pm = ca.MX.sym("x", 2), ca.MX.sym("p", 2)
    inner = ca.Function("inner", [x, p], [ca.vertcat(x[0] * p[1], x[1] + p[0], ca.sumsqr(x))])
    out = ca.Function("xpm_metrics", [xm, pm], [inner(xm, pm) + 1.0])
    assert f.sz_res() > out.sz_arg() > f.sz_arg()   # the orders meant
    got, ref = _asan_run(f, tmp_path, out=out)
    _check_asan_numbers(f, got, ref, 3, 2)
    np.testing.assert_allclose(got["OUT"][0].reshape(2, 3), np.array(ref["OUT"]), rtol=1e-14)


# -- a fifth sample (seed 5) -----------------------------------------------------------------------

def _decay():
    """x' = -a x + b: RK4's step is the Taylor polynomial of exp(-a h) to 4th order (exactly)."""
    m = Model("decay")
    x = m.state("x", "m")
    a = m.param("a", 1.0, "1/s", "positive")
    b = m.param("b", 0.0, "m/s")
    m.set_dynamics(x=-a * x + b)
    return m


def _rk4_decay(a, b, x0, h, N):
    """x_{k+1} = g x_k + c b with g = 1 - ah + (ah)^2/2 - (ah)^3/6 + (ah)^4/24 and, for the
    constant b, c = h (1 - ah/2 + (ah)^2/6 - (ah)^3/24) (the same polynomial, integrated)."""
    z = a * h
    g = 1 - z + z ** 2 / 2 - z ** 3 / 6 + z ** 4 / 24
    c = h * (1 - z / 2 + z ** 2 / 6 - z ** 3 / 24)
    x = x0
    for _ in range(N):
        x = g * x + c * b
    return x


@pytest.mark.parametrize("backend", BACKENDS)
def test_named_monte_carlo_mixes_per_run_arrays_and_scalars(backend, private_cache):
    """params {"a": [1, 2, 4], "b": 0.5}: the scalar b is every run's, beside a's per-run array."""
    st = _decay().step(0.1)
    r = sim.monte_carlo(st, {"x": 1.0}, 5, {"a": [1.0, 2.0, 4.0], "b": 0.5}, backend=backend,
                        openmp=False)
    want = [_rk4_decay(a, 0.5, 1.0, 0.1, 5) for a in (1.0, 2.0, 4.0)]
    np.testing.assert_allclose(r.final[:, 0], want, rtol=1e-14)
    assert r.params["b"].tolist() == [0.5, 0.5, 0.5] and r.params["a"].tolist() == [1, 2, 4]


@pytest.mark.parametrize("backend", BACKENDS)
def test_monte_carlo_of_one_run_is_allowed(backend, private_cache):
    """M = 1 is the smallest number of runs (params of shape (1, np)): accepted, x_3 = p^3 x_0."""
    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    f = ca.Function("one_run", [x, p], [p * x], ["x", "p"], ["x_next"])
    r = sim.monte_carlo(f, [1.5], 3, [[2.0]], backend=backend, openmp=False)
    assert r.final.tolist() == [[12.0]]


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_model_without_states_steps_its_outputs(backend, private_cache):
    """A pure gain y = k u (no state): its step has an empty x and x_next of the same (0, 1)
    shape, and the run gives y_k = k u_k."""
    m = Model("gain")
    u = m.input("u", "N")
    k = m.param("k", 3.0)
    m.output("y", k * u, "N")
    st = m.step(0.1)
    assert st.function.size_in(0) == (0, 1) and st.function.size_out(0) == (0, 1)
    r = sim.simulate(st, {}, 3, inputs={"u": np.array([1.0, 2.0, 4.0])}, backend=backend)
    assert r.x.shape == (4, 0) and r["y"].tolist() == [3.0, 6.0, 12.0]


def test_a_flat_input_for_an_empty_per_step_input_is_refused_with_its_own_shape():
    """A step whose u has no entries, given a flat (3,) array: refused, the message showing the
    shape given, (3,) (not a reshaped (3, 1))."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u", 0)
    f = ca.Function("u0", [x, u], [2 * x], ["x", "u"], ["x_next"])
    with pytest.raises(ParameterError, match=r"must have shape \(3, 0\) \(got \(3,\)\)"):
        sim.simulate(f, [1.0], 3, inputs=np.zeros(3), backend="vm")



# -- a class: every refusal of the module on both sides of its boundary, and the boundary accepted --
#
# The survivors of every sample included refusals whose comparison was flipped to one side
# (`!=` -> `>` or `<`, `<` -> `<=`, a number in the message): a test that tries only a larger
# shape, or never the smallest value allowed, lets them through. Each rule below is tried with a
# value just above and just below it, the message checked with the numbers it must carry.

def _fx(n_x=3, n_xdot=None, extra=()):
    x = ca.SX.sym("x", n_x)
    ins = [x] + [ca.SX.sym(nm, n) for nm, n in extra]
    xd = x[:n_xdot] if n_xdot is not None and n_xdot <= n_x else \
        ca.vertcat(x, ca.SX.zeros((n_xdot or n_x) - n_x))
    return ca.Function("f", ins, [xd], ["x"] + [nm for nm, _ in extra], ["xdot"])


def _step_of(ins, outs, name="s"):
    return ca.Function(name, ins, outs)


_X3 = ca.SX.sym("x", 3)
_REFUSALS = {
    # rk4_step / closed_loop_step: h
    "h 0": (lambda: sim.rk4_step(_fx(), 0.0), ParameterError, r"'h': must be a finite number > 0"),
    "h < 0": (lambda: sim.rk4_step(_fx(), -1e-3), ParameterError, r"'h': must be a finite"),
    "h nan": (lambda: sim.rk4_step(_fx(), float("nan")), ParameterError, r"'h': must be a finite"),
    "h inf": (lambda: sim.rk4_step(_fx(), float("inf")), ParameterError, r"'h': must be a finite"),
    "h text": (lambda: sim.rk4_step(_fx(), "x"), ParameterError, r"'h': must be a number"),
    # rk4_step: shapes, inputs, outputs
    "xdot larger": (lambda: sim.rk4_step(_fx(3, 4), 0.1), ValueError,
                    r"^f: xdot has shape \(4, 1\) but x has \(3, 1\)$"),
    "xdot smaller": (lambda: sim.rk4_step(_fx(3, 2), 0.1), ValueError,
                     r"^f: xdot has shape \(2, 1\) but x has \(3, 1\)$"),
    "no input": (lambda: sim.rk4_step(ca.Function("c", [], [ca.DM(1.0)]), 0.1), ValueError,
                 r"^c needs a state input and an xdot output$"),
    "no output": (lambda: sim.rk4_step(ca.Function("c", [_X3], []), 0.1), ValueError,
                  r"^c needs a state input and an xdot output$"),
    # closed_loop_step: input counts by role, p shapes, u shapes
    "plant 1 input": (lambda: sim.closed_loop_step(_fx(1), _fx(1), 0.1), ValueError,
                      r"^plant f must have 2 or 3 inputs, has 1$"),
    "plant 4 inputs": (lambda: sim.closed_loop_step(
        _fx(1, extra=(("u", 1), ("p", 1), ("q", 1))), _fx(1), 0.1), ValueError,
        r"^plant f must have 2 or 3 inputs, has 4$"),
    "controller 3 inputs": (lambda: sim.closed_loop_step(
        _fx(1, extra=(("u", 1),)), _fx(1, extra=(("p", 1), ("q", 1))), 0.1), ValueError,
        r"^controller f must have 1 or 2 inputs, has 3$"),
    "update 3 inputs": (lambda: sim.closed_loop_step(
        _fx(1, extra=(("u", 1),)), _fx(1), 0.1, update=_fx(1, extra=(("p", 1), ("q", 1)))),
        ValueError, r"^update f must have 1 or 2 inputs, has 3$"),
    "p smaller": (lambda: sim.closed_loop_step(
        _fx(1, extra=(("u", 1), ("p", 3))), _fx(1, extra=(("p", 2),)), 0.1), ValueError,
        r"^parameter shapes differ: \(3, 1\) vs \(2, 1\) \(f\)$"),
    "update p larger": (lambda: sim.closed_loop_step(
        _fx(1, extra=(("u", 1), ("p", 2))), _fx(1), 0.1, update=_fx(1, extra=(("p", 3),))),
        ValueError, r"^parameter shapes differ: \(2, 1\) vs \(3, 1\) \(f\)$"),
    "u larger": (lambda: sim.closed_loop_step(_fx(1, extra=(("u", 1),)), _fx(1, 2), 0.1),
                 ValueError, r"^controller output \(2, 1\) does not match plant input u \(1, 1\)$"),
    "u smaller": (lambda: sim.closed_loop_step(_fx(1, extra=(("u", 2),)), _fx(1), 0.1),
                  ValueError, r"^controller output \(1, 1\) does not match plant input u \(2, 1\)$"),
    # simulate: the step
    "step not a Function": (lambda: sim.simulate(lambda x: x, [0.0], 2), ParameterError,
                            r"'step': must be a Step .* \(got 'function'\)"),
    "step 0 inputs": (lambda: sim.simulate(ca.Function("z", [], [ca.DM(1.0)]), [], 2),
                      ParameterError, r"z has 0 inputs and 1 outputs"),
    "step 4 inputs": (lambda: sim.simulate(_fx(1, extra=(("a", 1), ("b", 1), ("c", 1))), [0.0], 2),
                      ParameterError, r"f has 4 inputs and 1 outputs"),
    "step 0 outputs": (lambda: sim.simulate(ca.Function("z", [_X3], []), [0, 0, 0], 2),
                       ParameterError, r"z has 1 inputs and 0 outputs"),
    "x_next larger": (lambda: sim.simulate(_fx(3, 4), [0, 0, 0], 2), ParameterError,
                      r"f: x_next \(4, 1\) differs from x \(3, 1\)"),
    "x_next smaller": (lambda: sim.simulate(_fx(3, 2), [0, 0, 0], 2), ParameterError,
                       r"f: x_next \(2, 1\) differs from x \(3, 1\)"),
    # simulate: names and vectors
    "names more": (lambda: sim.simulate(_fx(), [0, 0, 0], 2, state_names="abcd", backend="vm"),
                   ParameterError, r"'state_names': must have 3 names"),
    "names fewer": (lambda: sim.simulate(_fx(), [0, 0, 0], 2, state_names="ab", backend="vm"),
                    ParameterError, r"'state_names': must have 3 names"),
    "x0 longer": (lambda: sim.simulate(_fx(), [0, 0, 0, 0], 2, backend="vm"), ParameterError,
                  r"'x0': must have 3 elements \(got \(4,\)\)"),
    "x0 shorter": (lambda: sim.simulate(_fx(), [0, 0], 2, backend="vm"), ParameterError,
                   r"'x0': must have 3 elements \(got \(2,\)\)"),
    "params longer": (lambda: sim.simulate(_fx(1, extra=(("p", 2),)), [0], 2, params=[1, 2, 3],
                                           backend="vm"), ParameterError,
                      r"'params': must have 2 elements \(got \(3,\)\)"),
    "params shorter": (lambda: sim.simulate(_fx(1, extra=(("p", 2),)), [0], 2, params=[1],
                                            backend="vm"), ParameterError,
                       r"'params': must have 2 elements \(got \(1,\)\)"),
    "inputs and params to 2": (lambda: sim.simulate(_fx(1, extra=(("p", 1),)), [0], 2,
                                                    params=[1], inputs=np.zeros((2, 1))),
                               ParameterError, r"'inputs': f has one input besides x"),
    "inputs to 1": (lambda: sim.simulate(_fx(1), [0], 2, inputs=np.zeros((2, 1))),
                    ParameterError, r"'inputs': f takes no per-step input"),
    "params to 1": (lambda: sim.simulate(_fx(1), [0], 2, params=[1.0]),
                    ParameterError, r"'params': f takes no parameters"),
    "u required": (lambda: sim.simulate(_fx(1, extra=(("u", 2), ("p", 1))), [0], 2, params=[1]),
                   ParameterError, r"'inputs': required by f \(input 'u', 2 values\)"),
    "p required": (lambda: sim.simulate(_fx(1, extra=(("u", 1), ("p", 2))), [0], 2,
                                        inputs=np.zeros((2, 1))),
                   ParameterError, r"'params': required by f \(input 'p', 2 values\)"),
    "u of 1 required": (lambda: sim.simulate(_fx(1, extra=(("u", 1), ("p", 1))), [0], 2,
                                             params=[1]),
                        ParameterError, r"'inputs': required by f \(input 'u', 1 values\)"),
    "p of 1 required": (lambda: sim.simulate(_fx(1, extra=(("u", 1), ("p", 1))), [0], 2,
                                             inputs=np.zeros((2, 1))),
                        ParameterError, r"'params': required by f \(input 'p', 1 values\)"),
    "inputs rows more": (lambda: sim.simulate(_fx(1, extra=(("u", 2),)), [0], 3,
                                              inputs=np.zeros((4, 2)), backend="vm"),
                         ParameterError, r"'inputs': must have shape \(3, 2\) \(got \(4, 2\)\)"),
    "inputs rows fewer": (lambda: sim.simulate(_fx(1, extra=(("u", 2),)), [0], 3,
                                               inputs=np.zeros((2, 2)), backend="vm"),
                          ParameterError, r"'inputs': must have shape \(3, 2\) \(got \(2, 2\)\)"),
    "inputs cols more": (lambda: sim.simulate(_fx(1, extra=(("u", 2),)), [0], 3,
                                              inputs=np.zeros((3, 3)), backend="vm"),
                         ParameterError, r"'inputs': must have shape \(3, 2\) \(got \(3, 3\)\)"),
    "inputs cols fewer": (lambda: sim.simulate(_fx(1, extra=(("u", 2),)), [0], 3,
                                               inputs=np.zeros((3, 1)), backend="vm"),
                          ParameterError, r"'inputs': must have shape \(3, 2\) \(got \(3, 1\)\)"),
    "flat inputs for 2": (lambda: sim.simulate(_fx(1, extra=(("u", 2),)), [0], 3,
                                               inputs=np.zeros(3), backend="vm"),
                          ParameterError, r"'inputs': must have shape \(3, 2\) \(got \(3,\)\)"),
    "scalar input": (lambda: sim.simulate(_fx(1, extra=(("u", 1),)), [0], 3, inputs=1.0,
                                          backend="vm"),
                     ParameterError, r"'inputs': must have shape \(3, 1\) \(got \(\)\)"),
    "h and dt": (lambda: sim.simulate(_fx(), [0, 0, 0], 2, h=0.1, dt=0.1), ParameterError,
                 r"'h': give h= \(the step length\), not both"),
    "dt 0": (lambda: sim.simulate(_fx(), [0, 0, 0], 2, dt=0.0), ParameterError,
             r"'h': must be a finite number > 0"),
    "fill bare": (lambda: sim.simulate(_fx(), [0, 0, 0], 2, fill=0.0), ParameterError,
                  r"'fill': applies to a named Step"),
    # monte_carlo
    "mc 1 input": (lambda: sim.monte_carlo(_fx(1), [0], 2, [[1.0]], backend="vm"), ValueError,
                   r"^f must take \(x, p\), \(x, u\) or \(x, u, p\) for monte_carlo, has 1 inputs$"),
    "mc u required": (lambda: sim.monte_carlo(_fx(1, extra=(("u", 1), ("p", 1))), [0], 2, [[1.0]]),
                      ParameterError, r"'inputs': required by f \(input 'u'\)"),
    "mc inputs to xp": (lambda: sim.monte_carlo(_fx(1, extra=(("p", 1),)), [0], 2, [[1.0]],
                                                inputs=np.zeros((2, 1))),
                        ParameterError, r"'inputs': f takes no per-step input"),
    "mc params cols more": (lambda: sim.monte_carlo(_fx(1, extra=(("p", 2),)), [0], 2,
                                                    np.zeros((2, 3)), backend="vm"),
                            ParameterError, r"'params': must have shape \(M, 2\) \(got \(2, 3\)\)"),
    "mc params cols fewer": (lambda: sim.monte_carlo(_fx(1, extra=(("p", 2),)), [0], 2,
                                                     np.zeros((2, 1)), backend="vm"),
                             ParameterError, r"'params': must have shape \(M, 2\) \(got \(2, 1\)\)"),
    "mc x0 runs more": (lambda: sim.monte_carlo(_fx(2, extra=(("p", 1),)), np.zeros((3, 2)), 2,
                                                np.ones((2, 1)), backend="vm"),
                        ParameterError, r"'x0': must have shape \(2,\) or \(2, 2\) \(got \(3, 2\)\)"),
    "mc x0 runs fewer": (lambda: sim.monte_carlo(_fx(2, extra=(("p", 1),)), np.zeros((1, 2)), 2,
                                                 np.ones((2, 1)), backend="vm"),
                         ParameterError, r"'x0': must have shape \(2,\) or \(2, 2\) \(got \(1, 2\)\)"),
    "mc x0 short": (lambda: sim.monte_carlo(_fx(2, extra=(("p", 1),)), [0.0], 2,
                                            np.ones((2, 1)), backend="vm"),
                    ParameterError, r"'x0': must have 2 elements \(got \(1,\)\)"),
    "mc inputs rows": (lambda: sim.monte_carlo(_fx(1, extra=(("u", 1), ("p", 1))), [0], 2,
                                               np.ones((2, 1)), inputs=np.zeros((3, 1))),
                       ParameterError,
                       r"'inputs': must have shape \(2, 1\) or \(2, 2, 1\) \(got \(3, 1\)\)"),
    "mc inputs runs": (lambda: sim.monte_carlo(_fx(1, extra=(("u", 1), ("p", 1))), [0], 2,
                                               np.ones((2, 1)), inputs=np.zeros((3, 2, 1))),
                       ParameterError,
                       r"'inputs': must have shape \(2, 1\) or \(2, 2, 1\) \(got \(3, 2, 1\)\)"),
    "mc store": (lambda: sim.monte_carlo(_fx(2, extra=(("p", 1),)), [0, 0], 2, np.ones((2, 1)),
                                         store=["q"], backend="vm"),
                 ParameterError, r"'store': unknown state \(states: x\[0\], x\[1\]\) \(got 'q'\)"),
    "mc store_outputs": (lambda: sim.monte_carlo(_fx(2, extra=(("p", 1),)), [0, 0], 2,
                                                 np.ones((2, 1)), store_outputs=["y"]),
                         ParameterError, r"'store_outputs': unknown output \(outputs: none\)"),
    "mc vm inputs": (lambda: sim.monte_carlo(_fx(1, extra=(("u", 1), ("p", 1))), [0], 2,
                                             np.ones((2, 1)), inputs=np.zeros((2, 1)),
                                             backend="vm"),
                     ParameterError, r"'backend': per-step inputs and stored outputs"),
}


@pytest.mark.parametrize("case", list(_REFUSALS))
def test_every_refusal_on_both_sides_of_its_boundary(case, private_cache):
    call, exc, rule = _REFUSALS[case]
    with pytest.raises(exc, match=rule):
        call()


def test_the_boundary_values_themselves_are_accepted():
    """The smallest h, a 1-entry state, one step, a shared x0 for M runs, x0 of exactly (M, nx)."""
    step = sim.rk4_step(_fx(1, extra=(("p", 1),)), 5e-324)     # the smallest positive double
    r = sim.simulate(step, [2.0], 1, params=[0.0], backend="vm")
    assert r.x[:, 0].tolist() == [2.0, 2.0] and r.names == ["x"]
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p")
    f = ca.Function("sc2", [x, p], [p * x], ["x", "p"], ["x_next"])
    a = sim.monte_carlo(f, [1.0, -1.0], 2, [[2.0], [3.0]], backend="vm")
    b = sim.monte_carlo(f, [[1.0, -1.0], [1.0, -1.0]], 2, [[2.0], [3.0]], backend="vm")
    assert a.final.tolist() == b.final.tolist() == [[4.0, -4.0], [9.0, -9.0]]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("who", ["plant", "controller", "update"])
def test_closed_loop_gives_p_to_exactly_the_functions_that_take_it(who, backend, private_cache):
    """Plant x' = -a x + u, controller u = -k x, update x+ = x + d; only ``who`` takes p (its
    one parameter), the others use the constants a = 1, k = 2, d = 0.25. Against RK4 by hand."""
    x, u, p = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("p")
    val = {"plant": 3.0, "controller": 0.5, "update": -0.5}[who]
    a = p if who == "plant" else 1.0
    k = p if who == "controller" else 2.0
    d = p if who == "update" else 0.25
    plant = ca.Function("plant", [x, u] + ([p] if who == "plant" else []), [-a * x + u])
    ctrl = ca.Function("ctrl", [x] + ([p] if who == "controller" else []), [-k * x])
    upd = ca.Function("upd", [x] + ([p] if who == "update" else []), [x + d])
    step = sim.closed_loop_step(plant, ctrl, 0.1, update=upd)
    assert step.size_in(1) == (1, 1)
    r = sim.simulate(step, [1.0], 4, params=[val], backend=backend)
    av, kv, dv = [val if who == w else c for w, c in (("plant", 1.0), ("controller", 2.0),
                                                        ("update", 0.25))]
    xs, us = [1.0], []
    for _ in range(4):
        xp = xs[-1] + dv
        uk = -kv * xp
        us.append(uk)
        xs.append(float(rk4_np(lambda s: -av * s + uk, np.array([xp]), 0.1)[0]))
    np.testing.assert_allclose(r.x[:, 0], xs, rtol=1e-14)
    np.testing.assert_allclose(r.outputs["i1"], us, rtol=1e-14)


# -- a class: the paths no test took (the coverage of the session's selection) ---------------------

def test_a_sim_result_copies_and_pickles_with_its_lazy_times():
    """SimResult.t is made on first use (``__getattr__``): any other missing attribute is an
    AttributeError (what copy and pickle probe for), so a result copies and pickles, t intact."""
    import copy
    import pickle
    x = ca.SX.sym("x")
    r = sim.simulate(ca.Function("dbl", [x], [2 * x]), [1.0], 3, backend="vm", h=0.5)
    with pytest.raises(AttributeError, match="nope"):
        r.nope
    for c in (copy.deepcopy(r), pickle.loads(pickle.dumps(r))):
        assert c.x[:, 0].tolist() == [1.0, 2.0, 4.0, 8.0] and c.t.tolist() == [0, 0.5, 1, 1.5]


def test_an_mx_step_runs_on_the_vm_in_leaves_of_ten(private_cache):
    """An MX step (an MX right-hand side under rk4_step): 25 steps of x' = -x/2 against the
    RK4 polynomial, and its run's leaves are blocks of 10 steps."""
    x = ca.MX.sym("x")
    step = sim.rk4_step(ca.Function("mxdecay", [x], [-0.5 * x]), 0.2)
    assert not step.is_a("SXFunction") and sim._leaf_size(step, 25) == 10
    r = sim.simulate(step, [1.0], 25, backend="vm")
    np.testing.assert_allclose(r.x[:, 0], [_rk4_decay(0.5, 0.0, 1.0, 0.2, k) for k in range(26)],
                               rtol=1e-14)


def test_without_a_compiler_simulate_and_monte_carlo_run_on_the_vm(monkeypatch, private_cache):
    """codegen.build_library returning None (no compiler): compile_run gives None and both runs
    fall back to the VM, with the same numbers (x+ = p x)."""
    monkeypatch.setattr(codegen, "build_library", lambda *a, **k: None)
    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    f = ca.Function("nocc", [x, p], [p * x], ["x", "p"], ["x_next"])
    assert sim.compile_run(f) is None
    r = sim.simulate(f, [1.0], 3, params=[3.0], backend="c")
    assert r.backend == "vm" and r.x[:, 0].tolist() == [1.0, 3.0, 9.0, 27.0]
    mc = sim.monte_carlo(f, [1.0], 2, [[2.0], [5.0]], backend="c")
    assert mc.backend == "vm" and mc.final[:, 0].tolist() == [4.0, 25.0]


def test_a_model_step_names_the_states_without_dynamics():
    """A bug: model_step read every state's dynamics before its own check, so a state without
    dynamics raised a bare KeyError('v') instead of the ModelError that names it."""
    m = Model("nodyn")
    m.state("x")
    m.state("v")
    m.set_dynamics(x=m.sym("v"))
    with pytest.raises(ModelError, match=r"model 'nodyn': no dynamics for states \['v'\]"):
        m.step(0.1)


def test_named_refusals_of_the_named_monte_carlo():
    st = _decay().step(0.1)
    with pytest.raises(ModelError, match=r"model 'decay': 'q' is not a parameter "
                                         r"\(its parameters: a, b\)"):
        sim.monte_carlo(st, {"x": 1.0}, 2, {"q": 1.0}, backend="vm")
    with pytest.raises(ModelError, match=r"model 'decay': 'y' is not a state"):
        sim.monte_carlo(st, {"y": 1.0}, 2, {"a": 1.0}, backend="vm")
    with pytest.raises(ModelError, match=r"model 'decay': no value for state 'x'"):
        sim.monte_carlo(st, {}, 2, {"a": 1.0}, backend="vm")
    with pytest.raises(ModelError, match=r"per-run parameter arrays differ in length"):
        sim.monte_carlo(st, {"x": 1.0}, 2, {"a": [1.0, 2.0], "b": [0.0, 1.0, 2.0]}, backend="vm")
    with pytest.raises(ModelError, match=r"model 'decay': 3 initial states for 2 parameter sets"):
        sim.monte_carlo(st, {"x": [1.0, 2.0, 3.0]}, 2, {"a": [1.0, 2.0]}, backend="vm")


@pytest.mark.parametrize("backend", BACKENDS)
def test_named_monte_carlo_x0_as_a_vector_or_per_run_with_shared_params(backend, private_cache):
    """x0 as a plain vector (every run), and x0 per run by name with one parameter set (tiled)."""
    st = _decay().step(0.1)
    a = sim.monte_carlo(st, [2.0], 3, {"a": [1.0, 3.0]}, backend=backend, openmp=False)
    np.testing.assert_allclose(a.final[:, 0], [_rk4_decay(v, 0.0, 2.0, 0.1, 3) for v in (1, 3)],
                               rtol=1e-14)
    b = sim.monte_carlo(st, {"x": [1.0, -2.0, 4.0]}, 3, {"a": 2.0, "b": 0.5}, backend=backend,
                        openmp=False)
    np.testing.assert_allclose(b.final[:, 0], [_rk4_decay(2.0, 0.5, v, 0.1, 3) for v in (1, -2, 4)],
                               rtol=1e-14)
    assert b.params["a"].tolist() == [2.0, 2.0, 2.0]


@pytest.mark.skipif(codegen.find_compiler() is None, reason="needs a C compiler")
def test_monte_carlo_inputs_per_run_are_read_with_the_runs_stride(private_cache):
    """x+ = p x + u0 - u1 with a different input sequence per run, (M, N, 2): run j reads its
    own rows (run stride N * nu = 6 values)."""
    x, u, p = ca.SX.sym("x"), ca.SX.sym("u", 2), ca.SX.sym("p")
    f = ca.Function("xup_runs", [x, u, p], [p * x + u[0] - u[1]], ["x", "u", "p"], ["x_next"])
    U = np.array([[[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]], [[10.0, 0.0], [20.0, 0.0], [0.0, 30.0]]])
    r = sim.monte_carlo(f, [0.0], 3, [[1.0], [2.0]], inputs=U, openmp=False)
    # p = 1: 1 + 2 + 3 = 6; p = 2: ((0 * 2 + 10) * 2 + 20) * 2 - 30 = 50
    assert r.final[:, 0].tolist() == [6.0, 50.0]


@pytest.mark.skipif(codegen.find_compiler() is None, reason="needs a C compiler")
def test_monte_carlo_of_an_x_u_step_takes_the_runs_from_per_run_inputs(private_cache):
    """An (x, u) step, one x0 for all, inputs (M, N, 1) with M = 2 runs of N = 3 steps: two runs
    (the first axis), each summing its own inputs."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    f = ca.Function("xu_runs", [x, u], [x + u], ["x", "u"], ["x_next"])
    U = np.array([[[1.0], [2.0], [3.0]], [[10.0], [20.0], [40.0]]])
    r = sim.monte_carlo(f, [0.5], 3, None, inputs=U, openmp=False)
    assert r.final[:, 0].tolist() == [6.5, 70.5]


# -- a sixth sample (seed 6) -----------------------------------------------------------------------

def test_quiet_stderr_silences_fd_2_and_gives_it_back():
    """Inside the block a write to file descriptor 2 goes nowhere; after it fd 2 is the same
    file as before (not a copy of stdout nor another descriptor)."""
    import os
    before = os.fstat(2)
    with sim.quiet_stderr():
        inside = os.fstat(2)
        os.write(2, b"unseen\n")
    after = os.fstat(2)
    assert (inside.st_dev, inside.st_ino) == (os.stat(os.devnull).st_dev,
                                              os.stat(os.devnull).st_ino)
    assert (after.st_dev, after.st_ino) == (before.st_dev, before.st_ino)
    with sim.quiet_stderr(False):
        assert (os.fstat(2).st_dev, os.fstat(2).st_ino) == (before.st_dev, before.st_ino)


def test_monte_carlo_refuses_a_scalar_input_by_name():
    x, u, p = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("p")
    f = ca.Function("xup_s", [x, u, p], [p * x + u], ["x", "u", "p"], ["x_next"])
    with pytest.raises(ParameterError, match=r"'inputs': must have shape \(3, 1\) or "
                                             r"\(2, 3, 1\) \(got \(\)\)"):
        sim.monte_carlo(f, [1.0], 3, [[1.0], [2.0]], inputs=1.0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_named_monte_carlo_of_a_model_without_parameters(backend, private_cache):
    """x' = -x, no parameters: each run from its own x0, x_N = g^N x_0 (g the RK4 polynomial).
    A bug on the VM: _fold_shared sliced the empty p off a 1-by-1 z as 1-by-0 (CasADi's rule for
    a 1-by-1 matrix) and vertcat refused it."""
    m = Model("free_decay")
    x = m.state("x")
    m.set_dynamics(x=-x)
    r = sim.monte_carlo(m.step(0.5), {"x": [1.0, -2.0]}, 2, None, backend=backend, openmp=False)
    np.testing.assert_allclose(r.final[:, 0], [_rk4_decay(1.0, 0.0, v, 0.5, 2) for v in (1, -2)],
                               rtol=1e-15)
    assert r.params == {}


def test_named_inputs_refuse_a_larger_array_with_the_named_rule():
    """An (N, nu + 1) array for a named step is refused by the named rule (its columns by name),
    before the bare Function's own check."""
    step = mass_spring().step(0.1)
    for shape in ((5, 2), (6, 1), (4, 1)):
        with pytest.raises(ParameterError, match=r"must have shape \(5, 1\) \(columns \['F'\]\) "
                                                 r"or be a dict by name"):
            sim.simulate(step, {"x": 0.0, "v": 0.0}, 5, inputs=np.zeros(shape), backend="vm")


def test_named_monte_carlo_takes_per_run_values_in_any_shape():
    """A bug: per-run values are counted by np.size, but a row [[1, 2, 4]] was kept as a (1, 3)
    column and the run matrix came out (1, 3): refused as params of the wrong shape. Now the
    three values are three runs, as a flat list is."""
    st = _decay().step(0.1)
    r = sim.monte_carlo(st, {"x": 1.0}, 4, {"a": [[1.0, 2.0, 4.0]]}, backend="vm")
    np.testing.assert_allclose(r.final[:, 0], [_rk4_decay(a, 0.0, 1.0, 0.1, 4) for a in (1, 2, 4)],
                               rtol=1e-14)


# -- round 4: the branches no test took (the session's coverage with --cov-branch) and results
# -- checked only loosely, by class of bug ------------------------------------------------------

@pytest.mark.parametrize("backend", BACKENDS)
def test_a_state_row_and_the_output_read_from_it_name_the_state(backend, private_cache):
    """x+ = 10 x from 1e308, y_k = x_k: x_1 = 10^309 overflows to Inf (state row 1), and y_1,
    the output of step 1, is read from that row. Row 1 is written before step 1 runs, so the
    state is named (the tie), as an Inf (not a NaN), at t = 1 step (no h given)."""
    x = ca.SX.sym("x")
    f = ca.Function("ten", [x], [10 * x, x], ["x"], ["x_next", "y"])
    with pytest.raises(SimulationError, match=r"^simulation produced Inf at step 1 "
                                              r"\(t = 1 \(steps\)\) in state\(s\) x$"):
        sim.simulate(f, [1e308], 4, backend=backend)
    # the same with a second, finite state: only the infinite one is named, with its time in s
    z = ca.SX.sym("z", 3)
    g = ca.Function("ten3", [z], [ca.vertcat(z[0], 10 * z[1], -10 * z[2]), z[1]],
                    ["z"], ["x_next", "y"])
    with pytest.raises(SimulationError, match=r"^simulation produced Inf at step 1 "
                                              r"\(t = 0\.25 s\) in state\(s\) b, c$"):
        sim.simulate(g, [1.0, 1e308, 1e308], 3, h=0.25, backend=backend,
                     state_names=["a", "b", "c"])
    # a NaN beside an Inf in the same row is reported as a NaN
    h = ca.Function("nan_inf", [z], [ca.vertcat(z[0] * 0 + np.inf, z[1] - z[1] + np.nan, z[2]),
                                     z[0]], ["z"], ["x_next", "y"])
    with pytest.raises(SimulationError, match=r"^simulation produced NaN at step 1 .* "
                                              r"in state\(s\) a, b$"):
        sim.simulate(h, [1.0, 1.0, 1.0], 3, h=0.25, backend=backend, state_names=["a", "b", "c"])


@pytest.mark.parametrize("backend", BACKENDS)
def test_an_output_non_finite_before_its_state_row_is_the_output(backend, private_cache):
    """y_k = 1/(x_k - 2) and x+ = x + 1 + 0 y from 0: y_2 is infinite during step 2 and makes
    state row 3 a NaN (0 * Inf): the output of step 2 comes before row 3 and is named. Then
    x+ = 1/(x - 2), y = x - 2 from 2.5: x_1 = 2, row 2 infinite before step 2 reads it."""
    x = ca.SX.sym("x")
    f = ca.Function("cnt", [x], [x + 1 + 0 * (1 / (x - 2)), 1 / (x - 2)], ["x"], ["x_next", "y"])
    with pytest.raises(SimulationError, match=r"^simulation produced NaN/Inf in output 'y' during "
                                              r"step 2 \(t = 1 s\)$"):
        sim.simulate(f, [0.0], 5, h=0.5, backend=backend)
    g = ca.Function("inv", [x], [1 / (x - 2), x - 2], ["x"], ["x_next", "y"])
    with pytest.raises(SimulationError, match=r"^simulation produced Inf at step 2 \(t = 1 s\) "
                                              r"in state\(s\) x$"):
        sim.simulate(g, [2.5], 5, h=0.5, backend=backend)


def test_a_sim_result_given_its_times_keeps_them_and_reads_by_name():
    """A SimResult built with its own t keeps that array (no times made from dt); a name that is
    neither a state nor an output is refused with both lists ('none' for no outputs); h is dt."""
    t = np.array([0.0, 0.5, 2.0])
    r = sim.SimResult(t=t, x=np.array([[1.0], [2.0], [3.0]]), names=["q"], dt=0.5)
    assert r.t is t and r.h == 0.5 and r["q"].tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(KeyError, match=r"no state or output named 'w' \(states: q; outputs: "
                                       r"none\)"):
        r["w"]
    with pytest.raises(AttributeError):
        r.missing_attribute
    r2 = sim.SimResult(t=None, x=np.arange(8.0).reshape(4, 2), names=["a", "b"], dt=None,
                       outputs={"u": np.array([5.0, 6.0, 7.0])})
    assert r2.t.tolist() == [0.0, 1.0, 2.0, 3.0] and r2.h is None
    assert list(r2.as_dict()) == ["t", "a", "b", "u"] and r2["u"].tolist() == [5.0, 6.0, 7.0]
    assert r2.final() == {"a": 6.0, "b": 7.0} and r2["b"].tolist() == [1.0, 3.0, 5.0, 7.0]


def test_csv_of_a_run_without_a_step_length_has_a_bare_t(tmp_path):
    x = ca.SX.sym("x")
    f = ca.Function("half", [x], [x / 2], ["x"], ["x_next"])
    r = sim.simulate(f, [4.0], 2, backend="vm", state_names=["q"])
    p = r.to_csv(tmp_path / "r.csv")
    assert p.read_text().splitlines() == ["t,q", "0,4", "1,2", "2,1"]


def test_the_run_cache_keeps_the_most_recently_used_runs(monkeypatch, private_cache):
    """The VM's run cache holds _RUN_CACHE_SIZE runs; a run used again is the most recent, so the
    least recently *used* one goes when a new run is added."""
    monkeypatch.setattr(sim, "_RUN_CACHE", {})
    x = ca.SX.sym("x")
    size = sim._RUN_CACHE_SIZE
    steps = [ca.Function(f"c{i}", [x], [x + i], ["x"], ["x_next"]) for i in range(size + 1)]
    for s in steps[:size]:
        sim.simulate(s, [0.0], 1, backend="vm")
    assert len(sim._RUN_CACHE) == size
    assert sim.simulate(steps[0], [0.0], 1, backend="vm").x[-1, 0] == 0.0   # used again
    assert sim.simulate(steps[size], [0.0], 1, backend="vm").x[-1, 0] == size
    kept = {k[1] for k in sim._RUN_CACHE}
    assert len(sim._RUN_CACHE) == size
    assert kept == {hash(s) for s in [steps[0]] + steps[2:]}   # steps[1]: least recently used


@pytest.mark.skipif(codegen.find_compiler() is None, reason="needs a C compiler")
def test_compile_run_again_is_the_same_run_and_a_cache_hit(private_cache):
    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    f = ca.Function("cr_hit", [x, p], [p * x], ["x", "p"], ["x_next"])
    a = sim.compile_run(f)
    b = sim.compile_run(f)
    assert b is a and codegen.last_compile_was_cache_hit() is True and not a.openmp
    c = sim.compile_run(f, openmp=True)
    assert c is not a and c.openmp
    X, outs, bad = a.trajectory(3, [1.0], [(np.array([2.0]), 0)])
    assert X[:, 0].tolist() == [1.0, 2.0, 4.0, 8.0] and outs == [] and bad is None
    XF, TR, TO = c.mc(2, 3, np.array([1.0, 3.0]), [(np.array([2.0, -1.0]), 0, 1)], rows=[0],
                      threads=1)
    assert XF[:, 0].tolist() == [8.0, -3.0] and TO is None   # run j reads p at a1 + j * r1
    assert TR[0, :, 0].tolist() == [1.0, 2.0, 4.0, 8.0]
    assert TR[1, :, 0].tolist() == [3.0, -3.0, 3.0, -3.0]


@pytest.mark.parametrize("N", [64, 65, 128, 64 * 64])
def test_vm_monte_carlo_fold_at_multiples_of_its_block(N, private_cache):
    """The shared-parameter fold in blocks of 64 at N = 64, 128, 4096 (no remainder) and one
    past: x+ = a x + 1 from 0 gives x_N = (a^N - 1)/(a - 1) exactly for a = 1/2 up to rounding."""
    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    f = ca.Function("aff", [x, p], [p * x + 1], ["x", "p"], ["x_next"])
    r = sim.monte_carlo(f, [0.0], N, [[0.5], [1.0]], backend="vm", openmp=False)
    assert r.final[0, 0] == pytest.approx((0.5 ** N - 1) / (0.5 - 1), rel=1e-15)
    assert r.final[1, 0] == N


def test_evaluate_refuses_an_argument_of_another_size_on_either_side():
    """A run Function's buffer reads exactly nnz values of each argument: one fewer (a read
    past the array) or one more is refused by name before the call."""
    x = ca.SX.sym("x", 2)
    run = sim._sim_function(ca.Function("d", [x], [x / 2], ["x"], ["x_next"]), 3, None, None)
    for bad in ([1.0], [1.0, 2.0, 3.0]):
        with pytest.raises(ValueError, match=r"input 'x0' of sim_d_3 needs 2 values, got "
                                             f"{len(bad)}$"):
            sim._evaluate(run, [np.array(bad)])
    assert sim._evaluate(run, [np.array([8.0, 4.0])]).tolist() == [[4.0, 2.0], [2.0, 1.0],
                                                                  [1.0, 0.5]]


@pytest.mark.parametrize("backend", BACKENDS)
def test_monte_carlo_stores_several_states_in_the_order_asked(backend, private_cache):
    """x+ = [x0 + x1, p x1]: stored as ['b', 'a'] for M = 3 runs, each column against the
    closed form a_k = a_0 + b_0 (1 - p^k)/(1 - p), b_k = b_0 p^k, in the order asked."""
    z, p = ca.SX.sym("z", 2), ca.SX.sym("p")
    f = ca.Function("geo", [z, p], [ca.vertcat(z[0] + z[1], p * z[1])], ["z", "p"], ["x_next"])
    P = [[0.5], [2.0], [-1.0]]
    X0 = [[0.0, 1.0], [1.0, 2.0], [3.0, -4.0]]
    r = sim.monte_carlo(f, X0, 4, P, backend=backend, openmp=False, store=["b", "a"],
                        state_names=["a", "b"])
    assert list(r.trajectories) == ["b", "a"]
    for j, ((a0, b0), (pj,)) in enumerate(zip(X0, P)):
        k = np.arange(5)
        np.testing.assert_allclose(r.trajectories["b"][j], b0 * pj ** k, rtol=1e-15)
        np.testing.assert_allclose(r.trajectories["a"][j], a0 + b0 * (1 - pj ** k) / (1 - pj),
                                   rtol=1e-15)
    np.testing.assert_allclose(r.final, [[a0 + b0 * (1 - pj ** 4) / (1 - pj), b0 * pj ** 4]
                                         for (a0, b0), (pj,) in zip(X0, P)], rtol=1e-15)


def test_a_bare_step_without_states_has_no_state_names(private_cache):
    """x of shape (0, 1), y = 2 u: no state, so no name (not the input's name 'x')."""
    x, u = ca.SX.sym("x", 0), ca.SX.sym("u")
    f = ca.Function("gain0", [x, u], [x, 2 * u], ["x", "u"], ["x_next", "y"])
    r = sim.simulate(f, [], 3, inputs=np.array([1.0, 2.0, 4.0]), backend="vm")
    assert r.names == [] and r.x.shape == (4, 0) and r["y"].tolist() == [2.0, 4.0, 8.0]


def _tower(fn):
    """The VM run's tower read from the Functions themselves: {block name: (steps, [the
    names of the blocks it calls, in order])}, a leaf calling none."""
    seen, todo = {}, [fn]
    while todo:
        g = todo.pop()
        if g.name() in seen:
            continue
        calls = []
        if g.is_a("MXFunction"):
            calls = [g.instruction_MX(k).which_function() for k in range(g.n_instructions())
                     if g.instruction_id(k) == ca.OP_CALL]
        seen[g.name()] = (g.size_out(0)[1], [c.name() for c in calls])
        todo += calls
    return seen


@pytest.mark.parametrize("N, leaf, calls", [(37, 3, 4), (48, 3, 4), (49, 3, 4), (12, 3, 4),
                                            (3, 3, 4), (4, 3, 4), (200, 5, 2), (1000, 1, 10)])
def test_the_vm_run_is_a_tower_of_at_most_calls_blocks_per_level(N, leaf, calls):
    """_sim_function's documented shape: leaves of at most `leaf` unrolled steps; a level calls
    one inner block at most `calls` times in sequence, then at most one smaller block for the
    remainder; as few levels as `calls` allows (the smallest L with calls^L leaves >= the
    number of leaves); the blocks' steps add up to N; and the run's numbers are x_k = x_0 / 2^k."""
    x = ca.SX.sym("x")
    run = sim._sim_function(ca.Function("d", [x], [x / 2], ["x"], ["x_next"]), N, None, None,
                            leaf=leaf, calls=calls)
    tower = _tower(run)
    n_leaves, levels_needed = -(-N // leaf), 0
    while calls ** levels_needed < n_leaves:
        levels_needed += 1

    def height(name):
        steps, called = tower[name]
        if not called:
            assert steps <= leaf, (name, steps)
            return 0
        inner = called[0]
        n_inner = sum(c == inner for c in called)
        rest = [c for c in called if c != inner]
        assert called[:n_inner] == [inner] * n_inner and n_inner <= calls, (name, called)
        assert len(rest) <= 1 and all(tower[c][0] < tower[inner][0] for c in rest), (name, called)
        assert sum(tower[c][0] for c in called) == steps, name
        return 1 + max(height(c) for c in set(called))

    assert tower[run.name()][0] == N
    assert height(run.name()) == max(levels_needed, 0)
    Y = sim._evaluate(run, [np.array([2.0 ** 40])])
    assert Y[:, 0].tolist() == [2.0 ** (40 - k) for k in range(1, N + 1)]


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_closed_loop_where_nothing_takes_p_has_a_0_by_1_p(backend, private_cache):
    """The docstring's rule: p is 0-by-1 when no Function takes it (an empty column, what
    simulate and monte_carlo pass for 'no parameters'); plant x' = -x + u, u = -x / 2 held over
    the step, from 2."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    step = sim.closed_loop_step(ca.Function("pl", [x, u], [-x + u]),
                                ca.Function("ct", [x], [-x / 2]), 0.2)
    assert step.size_in(1) == (0, 1) and step.name_in() == ["i0", "p"]
    r = sim.simulate(step, [2.0], 3, backend=backend)
    xs = [2.0]
    for _ in range(3):
        uk = -xs[-1] / 2
        xs.append(float(rk4_np(lambda s: -s + uk, np.array([xs[-1]]), 0.2)[0]))
    np.testing.assert_allclose(r.x[:, 0], xs, rtol=1e-15)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("who", ["controller", "update"])
def test_a_p_shaped_unlike_x_given_to_the_controller_or_the_update_alone(who, backend,
                                                                          private_cache):
    """p = [g, d] (2 values) for a 1-state loop, taken by the controller alone (u = -g x + d)
    or the update alone (x+ = g x + d): p's shape is read from that Function's own p input, not
    from another input of the same Function (x's shape differs). Against RK4 by hand."""
    x, u, p = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("p", 2)
    plant = ca.Function("pl", [x, u], [-x + u])
    if who == "controller":
        ctrl, upd = ca.Function("ct", [x, p], [-p[0] * x + p[1]]), None
    else:
        ctrl, upd = ca.Function("ct", [x], [-x]), ca.Function("up", [x, p], [p[0] * x + p[1]])
    step = sim.closed_loop_step(plant, ctrl, 0.1, update=upd)
    assert step.size_in(1) == (2, 1)
    g, d = 0.5, 0.25
    r = sim.simulate(step, [1.0], 3, params=[g, d], backend=backend)
    xs = [1.0]
    for _ in range(3):
        xp = g * xs[-1] + d if who == "update" else xs[-1]
        uk = -g * xp + d if who == "controller" else -xp
        xs.append(float(rk4_np(lambda s: -s + uk, np.array([xp]), 0.1)[0]))
    np.testing.assert_allclose(r.x[:, 0], xs, rtol=1e-15)


@pytest.mark.parametrize("backend", BACKENDS)
def test_named_monte_carlo_of_two_states_from_one_x0_for_every_run(backend, private_cache):
    """x' = v, v' = -w x (w per run): one x0 (by name, or a vector) is repeated for the M = 2
    runs whatever the number of states; against RK4 by hand."""
    m = Model("osc")
    x, v = m.state("x"), m.state("v")
    w = m.param("w", 1.0)
    m.set_dynamics(x=v, v=-w * x)
    st = m.step(0.1)
    ref = []
    for wj in (1.0, 4.0):
        s = np.array([1.0, -0.5])
        for _ in range(3):
            s = rk4_np(lambda q: np.array([q[1], -wj * q[0]]), s, 0.1)
        ref.append(s)
    for x0 in ({"x": 1.0, "v": -0.5}, [1.0, -0.5]):
        r = sim.monte_carlo(st, x0, 3, {"w": [1.0, 4.0]}, backend=backend, openmp=False)
        np.testing.assert_allclose(r.final, ref, rtol=1e-14)


def test_monte_carlo_refuses_params_of_three_dimensions():
    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    f = ca.Function("sc", [x, p], [p * x], ["x", "p"], ["x_next"])
    with pytest.raises(ParameterError, match=r"'params': must have shape \(M, 1\) "
                                             r"\(got \(2, 1, 1\)\)"):
        sim.monte_carlo(f, [1.0], 2, np.ones((2, 1, 1)), backend="vm")


def test_a_model_without_inputs_takes_an_empty_dict_of_inputs():
    m = Model("decay0")
    x = m.state("x")
    m.set_dynamics(x=-x)
    r = sim.simulate(m.step(0.5), {"x": 2.0}, 2, inputs={}, backend="vm")
    np.testing.assert_allclose(r["x"], [_rk4_decay(1.0, 0.0, 2.0, 0.5, k) for k in range(3)],
                               rtol=1e-15)


@pytest.mark.skipif(codegen.find_compiler() is None, reason="needs a C compiler")
def test_compiled_run_without_the_check_computes_past_an_inf(private_cache):
    """CompiledRun.run has no NaN/Inf check: x+ = 10 x from 1e307 is 1e308, then Inf in every
    row after (computed, not left unwritten where a check would have stopped)."""
    x = ca.SX.sym("x")
    run = sim.compile_run(ca.Function("ten_c", [x], [10 * x], ["x"], ["x_next"]))
    Y = run.run(5, [1e307])
    assert Y[0, 0] == pytest.approx(1e308, rel=1e-15) and np.all(np.isposinf(Y[1:, 0]))
    X, _, bad = run.trajectory(5, [1e307])
    assert bad == (2, 0) and X[2, 0] == np.inf


def test_a_leaf_holds_about_two_thousand_instructions_within_its_bounds():
    """_leaf_size's rule: floor(2000 / instructions) steps, at most 64, at least one, at most N
    (SX); 10 for MX, at most N. x -> sin(x) + x/2 chained k = 1, 250, 800 times: at most 31,
    667 to 1000, and more than 2000 instructions (CasADi's own count)."""
    x = ca.SX.sym("x")

    def chain(k):
        e = x
        for _ in range(k):
            e = ca.sin(e) + 0.5 * x
        return ca.Function(f"chain{k}", [x], [e])

    tiny, mid, big = chain(1), chain(250), chain(800)
    # the ranges that fix the expected sizes (CasADi 3.6/3.7 count 6, 753 and 2403)
    assert tiny.n_instructions() <= 31 and 667 <= mid.n_instructions() <= 1000 < 2000 < \
        big.n_instructions()
    assert [sim._leaf_size(tiny, n) for n in (1, 5, 64, 65, 10 ** 6)] == [1, 5, 64, 64, 64]
    assert [sim._leaf_size(mid, n) for n in (1, 2, 3, 100)] == [1, 2, 2, 2]
    assert [sim._leaf_size(big, n) for n in (1, 2, 100)] == [1, 1, 1]
    mx = ca.MX.sym("x")
    f = ca.Function("mxs", [mx], [ca.sin(mx)])
    assert [sim._leaf_size(f, n) for n in (3, 10, 11, 500)] == [3, 10, 10, 10]


@pytest.mark.skipif(codegen.find_compiler() is None, reason="needs a C compiler")
def test_a_stored_output_without_entries_is_an_empty_array_per_step(private_cache):
    """A bug (seed 9): a stored output with no entries (e of shape (0, 1)) was read as the
    column at its offset, i.e. the NEXT stored output's values (or failed on a missing array
    when stored alone). It is (M, N, 0), the (M, N, size) rule with size 0; beside it a = 3 x is
    (M, N) with its own values. x+ = p x from 1 for p = 2, -1."""
    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    f = ca.Function("emp", [x, p], [p * x, ca.SX(0, 1), 3 * x], ["x", "p"],
                    ["x_next", "e", "a"])
    r = sim.monte_carlo(f, [1.0], 3, [[2.0], [-1.0]], store_outputs=["e", "a"], openmp=False)
    assert r.outputs["e"].shape == (2, 3, 0)
    assert r.outputs["a"].tolist() == [[3.0, 6.0, 12.0], [3.0, -3.0, 3.0]]
    alone = sim.monte_carlo(f, [1.0], 3, [[2.0], [-1.0]], store_outputs=["e"], openmp=False)
    assert alone.outputs["e"].shape == (2, 3, 0) and alone.final[:, 0].tolist() == [8.0, -1.0]


@pytest.mark.skipif(codegen.find_compiler() is None, reason="needs a C compiler")
def test_stored_outputs_after_a_sparse_output_are_read_where_the_driver_wrote_them(
        private_cache):
    """A bug: the stored outputs' offsets counted a sparse output's nonzeros, but the driver
    runs the dense step and writes its dense entries: D = diag(x) (2 nonzeros, 4 entries) put
    a = 3 x_0 two places early (a read D's zeros) and D read [d00, 0]. Now D is its 4 entries
    column by column, as simulate gives it, and a its own values; x+ = p x from (1, 2), p = 2."""
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p")
    f = ca.Function("spo", [x, p], [p * x, ca.diag(x), 3 * x[0]], ["x", "p"],
                    ["x_next", "D", "a"])
    r = sim.monte_carlo(f, [1.0, 2.0], 2, [[2.0], [-1.0]], store_outputs=["D", "a"],
                        openmp=False)
    assert r.outputs["a"].tolist() == [[3.0, 6.0], [3.0, -3.0]]
    assert r.outputs["D"].tolist() == [[[1.0, 0.0, 0.0, 2.0], [2.0, 0.0, 0.0, 4.0]],
                                       [[1.0, 0.0, 0.0, 2.0], [-1.0, 0.0, 0.0, -2.0]]]
    s = sim.simulate(f, [1.0, 2.0], 2, params=[2.0], backend="c")
    assert [Dk.ravel(order="F").tolist() for Dk in s.outputs["D"]] == r.outputs["D"][0].tolist()


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_sparse_parameter_input_is_placed_by_its_nonzeros(backend, private_cache):
    """A bug: the C driver runs the dense step, which reads a parameter input's dense entries,
    but simulate passed its nonzeros: p = diag(2, 3) (2 nonzeros, 4 entries) read [2, 3] as
    p00, p10 and past the array for p01, p11. x+ = p x from (1, 1): (2, 3), (4, 9), both
    backends alike. monte_carlo (whose VM fold and C driver both index dense columns) refuses
    a sparse input by name, before any build."""
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", ca.Sparsity.diag(2))
    f = ca.Function("spp", [x, p], [ca.mtimes(p, x)], ["x", "p"], ["x_next"])
    r = sim.simulate(f, [1.0, 1.0], 2, params=[2.0, 3.0], backend=backend)
    assert r.x.tolist() == [[1.0, 1.0], [2.0, 3.0], [4.0, 9.0]]
    with pytest.raises(ValueError, match=r"^input 'p' of spp must be dense for monte_carlo "
                                         r"\(2-by-2 with 2 nonzeros\)"):
        sim.monte_carlo(f, [1.0, 1.0], 2, [[2.0, 3.0]], backend=backend)


def test_run_bytes_per_step_counts_a_sparse_output_densified():
    """Both backends store a sparse output with all its entries (diag(x): 9 of them for 3
    nonzeros), so the memory estimate counts 3 (x) + 9 (D), three copies of 8 bytes."""
    x = ca.SX.sym("x", 3)
    f = ca.Function("dg", [x], [x, ca.diag(x)])
    assert f.nnz_out(1) == 3 and sim.run_bytes_per_step(f) == 3 * 8 * (3 + 9)
