"""Tests of gnc_sym.simulate: RK4 order, mapaccum runs, NaN reporting, Monte Carlo."""

import math

import casadi as ca
import numpy as np
import pytest
import scipy.linalg

from gnc_sym import codegen, simulate as sm
from gnc_sym.errors import OutputExistsError, ParameterError, SimulationError

needs_cc = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")

A = np.array([[0.0, 1.0, 0.0], [-2.0, -0.3, 1.0], [0.0, 0.0, -0.5]])


pytestmark = pytest.mark.usefixtures("private_cache")


def linear_rhs():
    x = ca.SX.sym("x", 3)
    return ca.Function("lin", [x], [ca.DM(A) @ x], ["x"], ["xdot"])


def pendulum():
    """Damped pendulum with torque: theta'' = -g/l sin(theta) - c theta' + u; p = [g/l, c]."""
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")
    p = ca.SX.sym("p", 2)
    xdot = ca.vertcat(x[1], -p[0] * ca.sin(x[0]) - p[1] * x[1] + u)
    return ca.Function("pend", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"])


def numpy_rk4(fun, x, h):
    k1 = fun(x)
    k2 = fun(x + h / 2 * k1)
    k3 = fun(x + h / 2 * k2)
    k4 = fun(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@pytest.mark.parametrize("backend", ["vm", pytest.param("c", marks=needs_cc)])
def test_rk4_linear_system_is_fourth_order(backend):
    x0 = np.array([1.0, -0.5, 2.0])
    T = 4.0
    exact = scipy.linalg.expm(A * T) @ x0
    errors = []
    for h in (0.2, 0.1, 0.05):
        N = round(T / h)
        res = sm.simulate(sm.rk4_step(linear_rhs(), h), x0, N, backend=backend, dt=h)
        assert res.backend == backend
        assert res.t[-1] == pytest.approx(T)
        errors.append(np.max(np.abs(res.x[-1] - exact)))
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(12 < r < 20 for r in ratios), ratios


def test_rk4_one_step_matches_taylor_series_of_expm():
    """For xdot = A x, one RK4 step is the 4th-order Taylor polynomial of exp(A h)."""
    h = 0.3
    step = sm.rk4_step(linear_rhs(), h)
    Ah = A * h
    taylor = sum(np.linalg.matrix_power(Ah, k) / math.factorial(k) for k in range(5))
    x0 = np.array([0.2, 1.0, -1.0])
    np.testing.assert_allclose(np.asarray(step(x0)).ravel(), taylor @ x0, rtol=1e-14)


def test_public_rk4_on_numpy_is_the_taylor_polynomial_and_rk4_step():
    """gnc_sym.simulate.rk4 is generic arithmetic: on numpy arrays one step of xdot = A x is the
    4th-order Taylor polynomial of exp(A h), and equals the CasADi rk4_step."""
    h = 0.3
    x0 = np.array([0.2, 1.0, -1.0])
    got = sm.rk4(lambda x: A @ x, x0, h)
    assert isinstance(got, np.ndarray) and got.shape == (3,)
    taylor = sum(np.linalg.matrix_power(A * h, k) / math.factorial(k) for k in range(5))
    np.testing.assert_allclose(got, taylor @ x0, rtol=1e-14)
    np.testing.assert_allclose(got, np.asarray(sm.rk4_step(linear_rhs(), h)(x0)).ravel(),
                               rtol=1e-14)


def test_rk4_step_keeps_input_names_and_rejects_bad_h():
    step = sm.rk4_step(pendulum(), 0.01)
    assert [step.name_in(i) for i in range(3)] == ["x", "u", "p"]
    assert step.name_out(0) == "x_next"
    for bad in (0.0, -0.1, float("nan"), "abc"):
        with pytest.raises(ParameterError):
            sm.rk4_step(pendulum(), bad)


@pytest.mark.parametrize("backend", ["vm", pytest.param("c", marks=needs_cc)])
def test_mapaccum_run_equals_python_reference_loop(backend):
    h, N = 0.05, 120
    p = np.array([9.81, 0.4])
    rng = np.random.default_rng(1)
    U = rng.normal(size=(N, 1))
    x0 = np.array([2.5, 0.0])
    res = sm.simulate(sm.rk4_step(pendulum(), h), x0, N, params=p, inputs=U, backend=backend,
                      state_names=["theta", "q"], dt=h)
    ref = [x0]
    for k in range(N):  # reference loop: numpy RK4 with hand-written dynamics
        u = U[k, 0]
        ref.append(numpy_rk4(lambda x: np.array([x[1], -p[0] * np.sin(x[0]) - p[1] * x[1] + u]),
                             ref[-1], h))
    np.testing.assert_allclose(res.x, np.array(ref), rtol=1e-11, atol=1e-12)
    assert res.names == ["theta", "q"]
    assert res.x.shape == (N + 1, 2) and res.t.shape == (N + 1,)
    assert res.final() == {"theta": pytest.approx(ref[-1][0]), "q": pytest.approx(ref[-1][1])}
    d = res.as_dict()
    assert set(d) == {"t", "theta", "q"}
    np.testing.assert_array_equal(d["q"], res.x[:, 1])


@needs_cc
def test_closed_loop_with_update_c_equals_vm_and_reference():
    """A logic state switched by `update` before the control law, u stored per step."""
    x = ca.SX.sym("x", 3)  # position, velocity, mode (0 -> go to +1, 1 -> go to -1)
    u = ca.SX.sym("u")
    p = ca.SX.sym("p", 2)  # gains kp, kd
    plant = ca.Function("dbl", [x, u], [ca.vertcat(x[1], u, 0)], ["x", "u"], ["xdot"])
    target = ca.if_else(x[2] < 0.5, 1.0, -1.0)
    ctrl = ca.Function("pd", [x, p], [-p[0] * (x[0] - target) - p[1] * x[1]], ["x", "p"], ["u"])
    switch = ca.Function("switch", [x], [ca.vertcat(x[0], x[1], ca.if_else(
        ca.logic_and(x[2] < 0.5, ca.fabs(x[0] - 1) < 0.05), 1, x[2]))], ["x"], ["x_plus"])
    step = sm.closed_loop_step(plant, ctrl, 0.02, update=switch)
    assert step.name_out(1) == "u"
    N, gains, x0 = 800, np.array([4.0, 3.0]), np.array([0.0, 0.0, 0.0])
    rc = sm.simulate(step, x0, N, params=gains, backend="c", dt=0.02,
                     state_names=["s", "v", "mode"])
    rv = sm.simulate(step, x0, N, params=gains, backend="vm", dt=0.02,
                     state_names=["s", "v", "mode"])
    np.testing.assert_allclose(rc.x, rv.x, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(rc.outputs["u"], rv.outputs["u"], rtol=1e-12, atol=1e-14)
    # python reference
    xs, us = [x0], []
    for _ in range(N):
        s, v, mode = xs[-1]
        if mode < 0.5 and abs(s - 1) < 0.05:
            mode = 1.0
        tgt = 1.0 if mode < 0.5 else -1.0
        uk = -gains[0] * (s - tgt) - gains[1] * v
        us.append(uk)
        xs.append(numpy_rk4(lambda z: np.array([z[1], uk, 0.0]), np.array([s, v, mode]), 0.02))
    np.testing.assert_allclose(rc.x, np.array(xs), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(rc.outputs["u"], us, rtol=1e-10, atol=1e-10)
    assert rc["mode"][-1] == 1.0 and rc.final()["s"] == pytest.approx(-1.0, abs=1e-3)


@pytest.mark.parametrize("backend", ["vm", pytest.param("c", marks=needs_cc)])
def test_nan_reports_step_time_and_state(backend):
    """xdot = x^2 from x(0) = 1 blows up at t = 1 (x = 1/(1 - t))."""
    x = ca.SX.sym("x", 2)
    f = ca.Function("blow", [x], [ca.vertcat(-x[0], x[1] ** 2)], ["x"], ["xdot"])
    with pytest.raises(SimulationError) as err:
        sm.simulate(sm.rk4_step(f, 0.1), [1.0, 1.0], 50, dt=0.1, backend=backend,
                    state_names=["calm", "wild"])
    msg = str(err.value)
    assert "wild" in msg and "calm" not in msg
    k = int(msg.split("at step ")[1].split()[0])
    t = float(msg.split("t = ")[1].split()[0])
    assert 10 < k < 50 and t == pytest.approx(k * 0.1)
    # the step before it is still finite: k is the first non-finite row
    ok = sm.simulate(sm.rk4_step(f, 0.1), [1.0, 1.0], k - 1, dt=0.1, backend=backend)
    assert np.all(np.isfinite(ok.x))


@pytest.mark.parametrize("backend", ["vm", pytest.param("c", marks=needs_cc)])
def test_nan_in_an_output_is_reported_before_the_state_it_precedes(backend):
    """x_{k+1} = x_k - 1 (xdot = -10, h = 0.1, exact under RK4) from 5.5 and y_k = sqrt(x_k):
    x_6 = -0.5 is finite but y_6 = sqrt(-0.5) is NaN, so the run fails during step 6, t = 0.6 s,
    naming the output; from a non-finite x0 it fails at step 0 (the C driver scans as it writes,
    the VM after the run: the same messages)."""
    x = ca.SX.sym("x")
    f = ca.Function("fall", [x], [ca.SX(-10.0)], ["x"], ["xdot"])
    rk = sm.rk4_step(f, 0.1)
    step = ca.Function("fall_y", [x], [rk(x), ca.sqrt(x)], ["x"], ["x_next", "y"])
    with pytest.raises(SimulationError, match=r"output 'y' during step 6 \(t = 0\.6 s\)"):
        sm.simulate(step, [5.5], 40, h=0.1, backend=backend)
    ok = sm.simulate(step, [5.5], 6, h=0.1, backend=backend)   # steps 0..5: all finite
    np.testing.assert_allclose(ok.outputs["y"], np.sqrt(5.5 - np.arange(6)), rtol=1e-15)
    with pytest.raises(SimulationError, match=r"NaN at step 0 \(t = 0 s\) in state\(s\) x"):
        sm.simulate(step, [np.nan], 3, h=0.1, backend=backend)


@needs_cc
def test_compiled_ship_loop_is_bitwise_the_vm_run():
    """The generated C (static inlined helpers, -fno-semantic-interposition -fno-math-errno
    -ffp-contract=off, the driver writing the result arrays and scanning them) gives the CasADi
    VM's numbers bit for bit: every state and the rudder of the ship-waypoints mission, past
    waypoint switches (floor, comparisons, atan, four sin/cos pairs per step)."""
    from gnc_sym.derivations import ship_scenarios as sc

    P = sc._resolve(None)
    wpm = sc._waypoint_manager(P)
    step = sc.closed_loop_step(wpm, P["h"])
    x0 = dict(zip(sc.STATE_NAMES, sc._x0(wpm)))
    c = sm.simulate(step, x0, 6000, params=sc._loop_params(P), backend="c")
    vm = sm.simulate(step, x0, 6000, params=sc._loop_params(P), backend="vm")
    assert c.backend == "c" and vm.backend == "vm"
    assert c.x[-1, 4] > c.x[0, 4]            # a waypoint switch happened
    assert np.array_equal(c.x, vm.x) and np.array_equal(c["delta"], vm["delta"])


def test_simulate_argument_checks():
    step = sm.rk4_step(pendulum(), 0.1)
    with pytest.raises(ParameterError, match="params"):
        sm.simulate(step, [0, 0], 5, inputs=np.zeros((5, 1)), backend="vm")
    with pytest.raises(ParameterError, match="inputs"):
        sm.simulate(step, [0, 0], 5, params=[1, 0], inputs=np.zeros((4, 1)), backend="vm")
    with pytest.raises(ParameterError, match="x0"):
        sm.simulate(step, [0, 0, 0], 5, params=[1, 0], inputs=np.zeros((5, 1)), backend="vm")
    with pytest.raises(ParameterError, match="N"):
        sm.simulate(step, [0, 0], 0, params=[1, 0], inputs=np.zeros((0, 1)), backend="vm")
    with pytest.raises(ParameterError, match="backend"):
        sm.simulate(step, [0, 0], 5, params=[1, 0], inputs=np.zeros((5, 1)), backend="gpu")


def test_to_csv_round_trip_and_refuses_overwrite(tmp_path):
    res = sm.simulate(sm.rk4_step(linear_rhs(), 0.1), [1, 0, 0], 10, backend="vm", dt=0.1,
                      state_names=["a", "b", "c"])
    path = res.to_csv(tmp_path / "run.csv")
    assert path.read_text().splitlines()[0] == "t [s],a,b,c"   # h is in s; states have no unit
    back = np.loadtxt(path, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(back, np.column_stack([res.t, res.x]))
    with pytest.raises(OutputExistsError):
        res.to_csv(path)
    res.to_csv(path, overwrite=True)


def _mc_step():
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 2)
    f = ca.Function("vdp", [x, p], [ca.vertcat(x[1], p[0] * (1 - x[0] ** 2) * x[1] - p[1] * x[0])],
                    ["x", "p"], ["xdot"])
    return sm.rk4_step(f, 0.02, name="vdp_step")


@needs_cc
def test_monte_carlo_openmp_equals_serial_and_single_runs():
    step = _mc_step()
    rng = np.random.default_rng(7)
    M, N = 16, 300
    P = np.column_stack([rng.uniform(0.2, 2.0, M), rng.uniform(0.5, 2.0, M)])
    x0s = rng.normal(size=(M, 2))
    omp = sm.monte_carlo(step, x0s, N, P, openmp=True, state_names=["y", "v"], store=["y"])
    ser = sm.monte_carlo(step, x0s, N, P, openmp=False, state_names=["y", "v"])
    assert omp.parallel == "openmp" and ser.parallel == "serial" and omp.backend == "c"
    np.testing.assert_allclose(omp.final, ser.final, rtol=1e-13, atol=1e-14)
    assert omp.final.shape == (M, 2) and omp.trajectories["y"].shape == (M, N + 1)
    for j in (0, 5, M - 1):
        single = sm.simulate(step, x0s[j], N, params=P[j], backend="vm", state_names=["y", "v"])
        np.testing.assert_allclose(omp.final[j], single.x[-1], rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(omp.trajectories["y"][j], single["y"], rtol=1e-11, atol=1e-12)
    np.testing.assert_array_equal(omp.final_dict()["v"], omp.final[:, 1])


def test_monte_carlo_vm_shared_x0():
    step = _mc_step()
    P = np.array([[1.0, 1.0], [0.5, 2.0], [1.5, 0.7]])
    res = sm.monte_carlo(step, [1.0, 0.0], 50, P, openmp=False, backend="vm")
    for j in range(3):
        single = sm.simulate(step, [1.0, 0.0], 50, params=P[j], backend="vm")
        np.testing.assert_allclose(res.final[j], single.x[-1], rtol=1e-12)


def test_monte_carlo_nested_fold_over_several_block_levels():
    """N = 64*64 + 5 exercises two nesting levels of the shared-parameter fold plus a remainder."""
    step = _mc_step()
    N = 64 * 64 + 5
    P = np.array([[0.8, 1.1], [1.3, 0.6]])
    res = sm.monte_carlo(step, [0.5, 0.1], N, P, openmp=False, backend="vm")
    flat = step.fold(N)  # CasADi's own fold, parameters repeated per step
    for j in range(2):
        ref = np.asarray(flat([0.5, 0.1], np.tile(P[j][:, None], (1, N)))).ravel()
        np.testing.assert_allclose(res.final[j], ref, rtol=1e-13, atol=1e-14)


def _mapaccum_reference(step, x0, N, U, p):
    """CasADi's own mapaccum of the step (p repeated per step): (X nx-by-N, further outputs)."""
    res = step.mapaccum(N).call([ca.DM(x0), ca.DM(U.T), ca.DM(np.tile(p[:, None], (1, N)))])
    return [np.asarray(ca.densify(r)) for r in res]


@pytest.mark.parametrize("N", [1, 2, 3, 4, 5, 13, 37, 100, 211])
def test_blocked_run_equals_mapaccum_for_awkward_sizes(N):
    """Leaves of 3 steps, at most 4 calls per level: several levels plus remainders at every one.

    The run's single output Y holds [x_{k+1}; u_k] per column; it must equal CasADi's mapaccum
    of the same step column for column, with U sliced per block and p shared by all blocks.
    """
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("p", 2)
    x_next = sm.rk4_step(pendulum(), 0.05)(x, u, p)
    step = ca.Function("pend_u", [x, u, p], [x_next, 2 * u + x[0]], ["x", "u", "p"],
                       ["x_next", "y"])
    rng = np.random.default_rng(N)
    U, pv, x0 = rng.normal(size=(N, 1)), np.array([9.81, 0.4]), np.array([0.3, -0.2])
    run = sm._sim_function(step, N, 1, 2, leaf=3, calls=4)
    assert run.name() == f"sim_pend_u_{N}" and run.name_in() == ["x0", "u", "p"]
    Y = sm._evaluate(run, [x0, U, pv])
    X_ref, Y_ref = _mapaccum_reference(step, x0, N, U, pv)
    np.testing.assert_allclose(Y[:, :2], X_ref.T, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(Y[:, 2], Y_ref.ravel(), rtol=1e-14, atol=1e-15)
    # the same through simulate with the default block sizes
    res = sm.simulate(step, x0, N, params=pv, inputs=U, backend="vm")
    np.testing.assert_allclose(res.x[1:], X_ref.T, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(res.outputs["y"], Y_ref.ravel(), rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("backend", ["vm", pytest.param("c", marks=needs_cc)])
def test_matrix_and_sparse_step_outputs_keep_their_layout(backend):
    """Per-step outputs of shape (2, 3) and a sparse diagonal come back as (N, r, c) arrays."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    M = ca.horzcat(x, 2 * x, ca.vertcat(u, -u))  # 2-by-3
    D = ca.diag(ca.vertcat(x[0], u))  # sparse 2-by-2
    step = ca.Function("mat", [x, u], [0.9 * x + u, M, D], ["x", "u"], ["x_next", "M", "D"])
    N = 57
    U = np.linspace(-1, 1, N)
    res = sm.simulate(step, [1.0, 2.0], N, inputs=U, backend=backend)
    assert res.outputs["M"].shape == (N, 2, 3) and res.outputs["D"].shape == (N, 2, 2)
    xs = res.x
    for k in (0, 1, 30, N - 1):
        np.testing.assert_allclose(res.outputs["M"][k], np.column_stack(
            [xs[k], 2 * xs[k], [U[k], -U[k]]]), rtol=1e-15)
        np.testing.assert_allclose(res.outputs["D"][k], np.diag([xs[k][0], U[k]]), rtol=1e-15)
        np.testing.assert_allclose(xs[k + 1], 0.9 * xs[k] + U[k], rtol=1e-15)


def test_long_run_work_memory_is_a_few_blocks_not_the_trajectory():
    """10^5 steps: the run's work vector holds a few blocks, not N (the stored values are written
    into the output, level by level, as soon as a block is done); the tower has two levels."""
    step = sm.rk4_step(linear_rhs(), 0.01)
    N = 100_000
    run = sm._sim_function(step, N, None, None)
    assert run.size_out(0) == (3, N)
    assert run.sz_w() < 3 * N / 10
    res = sm.simulate(step, [1.0, 0.0, 0.0], N, backend="vm", dt=0.01)
    expm = scipy.linalg.expm(A * N * 0.01) @ np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(res.x[-1], expm, rtol=1e-9, atol=1e-12)
