"""The named-signal API (issue 9): values by name, loops composed by signal name, compiled once."""
import math
import os

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla

from gnc_sym import codegen
from gnc_sym.control import state_feedback
from gnc_sym.design import lqr
from gnc_sym.errors import ModelError, ParameterError
from gnc_sym.linear import augment_integral
from gnc_sym.model import Model, interconnect
from gnc_sym.simulate import monte_carlo, simulate


def nomoto_ship():
    m = Model("ship")
    N, E, psi, r = (m.state(n) for n in ("N", "E", "psi", "r"))
    delta = m.input("delta", "rad")
    T = m.param("T", 22.0, "s", "positive")
    K = m.param("K", 0.1, "1/s", "nonzero")
    U = m.param("U", 5.0, "m/s", "positive")
    m.set_dynamics(N=U * ca.cos(psi), E=U * ca.sin(psi), psi=r, r=(K * delta - r) / T)
    return m


def pd(Kp=2.0, Kd=20.0, psi_ref=0.5):
    c = Model("pd")
    psi, r = c.input("psi"), c.input("r")
    c.output("delta", -c.param("Kp", Kp) * (psi - c.param("psi_ref", psi_ref))
             - c.param("Kd", Kd) * r)
    return c


def test_composed_loop_linearises_to_the_hand_closed_loop():
    """ψ̇ = r, ṙ = (K δ − r)/T with δ = −Kp(ψ − ψ_r) − Kd r: by hand
    A_cl[ψ, r] = [[0, 1], [−K Kp/T, −(1 + K Kd)/T]] and ∂Ė/∂ψ = U at ψ = 0."""
    loop = interconnect([nomoto_ship(), pd()], name="hdg")
    assert loop.input_names == [] and loop.output_names == ["delta"]
    assert set(loop.param_names) == {"T", "K", "U", "Kp", "Kd", "psi_ref"}
    T, K, Kp, Kd = 30.0, 0.2, 3.0, 15.0
    A = loop.linearise(params={"T": T, "K": K, "Kp": Kp, "Kd": Kd}).A
    i, j = loop.state_names.index("psi"), loop.state_names.index("r")
    np.testing.assert_allclose(A[np.ix_([i, j], [i, j])],
                               [[0, 1], [-K * Kp / T, -(1 + K * Kd) / T]], rtol=1e-14)
    assert A[loop.state_names.index("E"), i] == pytest.approx(5.0)


def _numpy_sampled_loop(x0, N, h, T, K, U, Kp, Kd, psi_ref):
    """Independent reference: δ computed at the start of the step and held; classical RK4."""
    def f(x, d):
        return np.array([U * math.cos(x[2]), U * math.sin(x[2]), x[3], (K * d - x[3]) / T])
    X, D = [np.array(x0, float)], []
    for _ in range(N):
        x = X[-1]
        d = -Kp * (x[2] - psi_ref) - Kd * x[3]
        k1 = f(x, d); k2 = f(x + h / 2 * k1, d); k3 = f(x + h / 2 * k2, d); k4 = f(x + h * k3, d)
        X.append(x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
        D.append(d)
    return np.array(X), np.array(D)


def test_held_signal_is_a_sampled_controller_and_results_come_by_name(private_cache):
    loop = interconnect([nomoto_ship(), pd()], name="hdg")
    step = loop.step(0.1, hold=["delta"])
    res = simulate(step, {"N": 0, "E": 0, "psi": 0, "r": 0}, 300, params={"Kp": 3.0})
    X, D = _numpy_sampled_loop([0, 0, 0, 0], 300, 0.1, 22.0, 0.1, 5.0, 3.0, 20.0, 0.5)
    for k, n in enumerate(["N", "E", "psi", "r"]):
        np.testing.assert_allclose(res[n], X[:, k], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(res["delta"], D, rtol=1e-12, atol=1e-14)
    assert res.params["Kp"] == 3.0 and res.params["T"] == 22.0 and res.h == 0.1
    with pytest.raises(KeyError, match="states: N, E, psi, r"):
        res["chi"]


def test_unheld_signal_is_evaluated_in_every_stage():
    """Continuous PD (no hold): differs from the sampled one by O(h) per step, not zero."""
    loop = interconnect([nomoto_ship(), pd()], name="hdg_c")
    a = simulate(loop.step(0.5), [0, 0, 0, 0], 40, backend="vm")
    b = simulate(loop.step(0.5, hold=["delta"]), [0, 0, 0, 0], 40, backend="vm")
    assert 1e-6 < np.max(np.abs(a["psi"] - b["psi"])) < 1e-1


def test_another_N_and_other_parameters_compile_nothing(private_cache):
    step = interconnect([nomoto_ship(), pd()], name="hdg_once").step(0.1, hold=["delta"])
    simulate(step, [0, 0, 0, 0], 500)
    files = set(os.listdir(private_cache))
    n = codegen.stats().compiles
    r2 = simulate(step, [0, 0, 0.1, 0], 2345, params={"T": 40.0, "Kd": 30.0})
    assert codegen.stats().compiles == n and set(os.listdir(private_cache)) == files
    assert r2.x.shape == (2346, 4) and r2.backend in ("c", "vm")


def test_values_by_name_refused_by_name():
    m = nomoto_ship()
    with pytest.raises(ModelError, match="4 state values needed .*nothing is broadcast"):
        m.linearise(x0=[0.3], u0=[0])
    with pytest.raises(ModelError, match="4 state values"):
        m.xdot([1.0], [0])
    with pytest.raises(ModelError, match="'chi' is not a state"):
        m.xdot({"N": 0, "E": 0, "psi": 0, "r": 0, "chi": 1}, {"delta": 0})
    with pytest.raises(ModelError, match="no value for state 'r'"):
        m.xdot({"N": 0, "E": 0, "psi": 0}, {"delta": 0})
    with pytest.raises(ParameterError, match="'T'.*> 0"):
        m.xdot([0, 0, 0, 0], [0], params={"T": -1})
    # by name and by position agree
    a = m.xdot({"r": 0.2, "psi": 0.1, "E": 0, "N": 0}, {"delta": 0.1}, params={"K": 0.3})
    b = m.xdot([0, 0, 0.1, 0.2], [0.1], params={"K": 0.3})
    np.testing.assert_array_equal(a, b)
    assert b[3] == pytest.approx((0.3 * 0.1 - 0.2) / 22.0, rel=1e-15)


def test_model_checks_at_the_point_of_the_mistake():
    m = Model("bad")
    v, r = m.state("v"), m.state("r")
    with pytest.raises(ModelError, match="scalar"):
        m.set_dynamics(v=ca.vertcat(-v, r))
    with pytest.raises(ModelError, match=r"symbol 'd' .*m\.param\('d'"):
        m.set_dynamics(v=-ca.SX.sym("d") * v)
    with pytest.raises(ModelError, match="'postive' .*did you mean 'positive'"):
        m.param("x", 1.0, domain="postive")
    with pytest.raises(ModelError, match="'w' is not a state"):
        m.set_dynamics(w=v)


def test_parameters_merge_by_name_and_must_agree():
    a, b = Model("a"), Model("b")
    xa, xb = a.state("xa"), b.state("xb")
    a.set_dynamics(xa=-a.param("k", 2.0) * xa)
    b.set_dynamics(xb=-b.param("k", 2.0) * xb)
    loop = interconnect([a, b])
    assert loop.param_names == ["k"]
    np.testing.assert_allclose(loop.xdot([1.0, 3.0], params={"k": 5.0}), [-5.0, -15.0])
    c = Model("c")
    xc = c.state("xc")
    c.set_dynamics(xc=-c.param("k", 3.0) * xc)
    with pytest.raises(ModelError, match="parameter 'k'"):
        interconnect([a, c])


def test_integral_action_controller_composed_by_name_matches_the_design():
    """LQR with integral action on the heading loop (ż = ψ): the composed loop's eigenvalues equal
    eig(A_a − B_a K) computed independently with numpy, and its integral state needs no wiring."""
    plant = Model("yaw")
    psi, r = plant.state("psi"), plant.state("r")
    delta = plant.input("delta")
    T, K = plant.param("T", 22.0, domain="positive"), plant.param("K", 0.1, domain="nonzero")
    plant.set_dynamics(psi=r, r=(K * delta - r) / T)
    plant.output("psi_m", psi)
    sys = plant.linearise()
    aug = augment_integral(sys, "psi_m")
    Q, R = np.diag([1e-3, 1.0, 10.0]), np.eye(1)
    Kg, S, E = lqr(aug.A, aug.B, Q, R)
    ctrl = state_feedback(aug, Kg, integral=["int_psi_m"], name="lqr_i")
    loop = interconnect([plant, ctrl], name="yaw_lqr_i")
    assert loop.state_names == ["psi", "r", "int_psi_m"] and loop.input_names == []
    A_cl = loop.linearise().A
    Ta, Ka = 22.0, 0.1
    A_a = np.array([[0, 1, 0], [0, 0, 1], [0, 0, -1 / Ta]])  # [z, psi, r] by hand
    B_a = np.array([[0], [0], [Ka / Ta]])
    ref = np.sort_complex(np.linalg.eigvals(A_a - B_a @ Kg))
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A_cl)), ref, rtol=1e-9)
    # the care solution satisfies the Riccati equation (scipy, independently)
    S2 = sla.solve_continuous_are(A_a, B_a, Q, R)
    np.testing.assert_allclose(S, S2, rtol=1e-8)
    # gains are run-time parameters: another K, same structure
    assert "K_delta_int_psi_m" in loop.param_names


def test_named_monte_carlo_matches_single_runs(private_cache):
    step = interconnect([nomoto_ship(), pd()], name="hdg_mc").step(0.1, hold=["delta"])
    Ts = np.array([15.0, 22.0, 40.0])
    mc = monte_carlo(step, {"N": 0, "E": 0, "psi": 0, "r": 0}, 400, {"T": Ts}, store=["psi"])
    for j, T in enumerate(Ts):
        single = simulate(step, [0, 0, 0, 0], 400, params={"T": T})
        np.testing.assert_allclose(mc.final[j], single.x[-1], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(mc.trajectories["psi"][j], single["psi"], rtol=1e-12,
                                   atol=1e-12)
    np.testing.assert_array_equal(mc.params["T"], Ts)
    assert np.all(mc.params["Kp"] == 2.0)
    with pytest.raises(ParameterError, match="'T'"):
        monte_carlo(step, [0, 0, 0, 0], 10, {"T": [1.0, -2.0]})


def test_monte_carlo_with_per_step_inputs_matches_simulate(private_cache):
    ship = nomoto_ship()
    step = ship.step(0.2)
    rng = np.random.default_rng(3)
    Uin = rng.uniform(-0.1, 0.1, size=(2, 150, 1))  # one rudder sequence per run
    mc = monte_carlo(step, [0, 0, 0, 0], 150, {"K": [0.1, 0.2]}, inputs=Uin)
    if mc.backend != "c":
        pytest.skip("per-step inputs in monte_carlo need a C compiler")
    for j, K in enumerate([0.1, 0.2]):
        one = simulate(step, [0, 0, 0, 0], 150, params={"K": K}, inputs={"delta": Uin[j, :, 0]})
        np.testing.assert_allclose(mc.final[j], one.x[-1], rtol=1e-12, atol=1e-12)


def test_subsystem_selects_and_orders_by_name():
    from gnc_sym.linear import StateSpace
    A = np.arange(9.0).reshape(3, 3)
    B = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    sys = StateSpace(A, B, np.eye(3), np.zeros((3, 2)), ["a", "b", "c"], ["u1", "u2"],
                     ["ya", "yb", "yc"])
    sub = sys.subsystem(["c", "a"], inputs=["u2"], outputs=["yc"])
    np.testing.assert_array_equal(sub.A, [[8.0, 6.0], [2.0, 0.0]])
    np.testing.assert_array_equal(sub.B, [[6.0], [2.0]])
    np.testing.assert_array_equal(sub.C, [[1.0, 0.0]])
    assert sub.state_names == ["c", "a"] and sub.input_names == ["u2"]
    with pytest.raises(ValueError, match="'d' is not a state"):
        sys.subsystem(["d"])


def test_readme_own_vehicle_example_runs_and_settles(private_cache, capsys):
    """The README's "Adding a vehicle of your own" code, as printed there: the integral LQR
    takes the heading to its setpoint (0.5 rad) with T changed at run time."""
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = text[text.index("## Adding a vehicle of your own"):]
    code = block[block.index("```python") + len("```python"):]
    code = code[:code.index("```")]
    ns = {}
    exec(compile(code, "README.md", "exec"), ns)
    assert ns["res"]["psi"][-1] == pytest.approx(0.5, abs=1e-3)
    assert ns["res"].params["T"] == 30.0


def test_python_api_speaks_python_and_the_cli_speaks_cli(tmp_path, capsys):
    """The same refusal: `force=True` from Python, `--force` from the command line."""
    from gnc_sym.cli import main
    from gnc_sym.errors import OutputExistsError
    from gnc_sym.io import refuse_existing_file
    f = tmp_path / "a.csv"
    f.write_text("keep me\n")
    with pytest.raises(OutputExistsError, match=r"pass force=True") as err:
        refuse_existing_file(f)
    assert "--force" not in str(err.value)
    assert main(["simulate", "ship-waypoints", "--steps", "10", "--out", str(f)]) == 2
    line = capsys.readouterr().err.strip()
    assert "use --force" in line and "force=True" not in line and len(line.splitlines()) == 1
    assert f.read_text() == "keep me\n"


def test_outputs_of_a_step_with_a_discrete_update_are_taken_once_after_it():
    """x⁺ = g(x) is applied once: a counter state k⁺ = k + 1 with output y = 10 k and a held
    signal s = k must give y_j = 10 (j + 1) and s_j = j + 1 after step j's update (by hand)."""
    a = Model("counter")
    k = a.state("k")
    a.set_dynamics(k=0)
    a.set_update(k=k + 1)
    a.output("y", 10 * k)
    a.output("s", k)
    b = Model("reader")
    z = b.state("z")
    b.set_dynamics(z=b.input("s"))
    loop = interconnect([a, b], outputs=["y", "s"])
    res = simulate(loop.step(1.0, hold=["s"]), {"k": 0.0, "z": 0.0}, 5, backend="vm")
    np.testing.assert_array_equal(res["y"], [10, 20, 30, 40, 50])
    np.testing.assert_array_equal(res["s"], [1, 2, 3, 4, 5])
    np.testing.assert_array_equal(res["z"], [0, 1, 3, 6, 10, 15])   # ż = s held over each step
