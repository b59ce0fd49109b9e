"""gnc_sym.sweep and ``gnc-sym montecarlo``: values from closed forms and numpy's Philox stream,
bitwise identity across chunkings, threads, a LocalCluster and real `dask scheduler`/`dask worker`
processes (one of them killed mid-sweep), and the refusals of the CLI."""
from __future__ import annotations

import csv
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time

import casadi as ca
import numpy as np
import pytest

from gnc_sym import sweep as sw
from gnc_sym.errors import GncError, ParameterError
from gnc_sym.simulate import monte_carlo, rk4_step

H = 0.1


def toy(N=40, metrics=True):
    """ẋ = −k (x − c): RK4 gives x_N = c + (x0 − c) R(−k h)^N, R(z) = 1 + z + z²/2 + z³/6 + z⁴/24."""
    x, p = ca.SX.sym("x"), ca.SX.sym("p", 2)
    f = ca.Function("f", [x, p], [-p[0] * (x - p[1])], ["x", "p"], ["xdot"])
    step = rk4_step(f, H, name=f"toy_step_{N}")
    m = None
    if metrics:
        xN, pp = ca.SX.sym("x"), ca.SX.sym("p", 2)
        m = ca.Function("toy_m", [xN, pp], [xN, ca.log(xN)], ["x", "p"], ["x_N", "log_x_N"])
    return sw.SweepProblem(name=f"toy{N}", step=step, x0=[2.0], N=N,
                           params={"k": 0.5, "c": 1.0}, domains={"k": "positive", "c": "real"}, metrics=m,
                           vary={"k": sw.Uniform(0.2, 2.0)}, state_names=["x"], dt=H)


def closed_form(k, c, x0=2.0, N=40):
    z = -np.asarray(k) * H
    R = 1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24
    return c + (x0 - c) * R ** N


def same(a, b):
    return (a.params.keys() == b.params.keys() and a.metrics.keys() == b.metrics.keys()
            and all(a.params[n].tobytes() == b.params[n].tobytes() for n in a.params)
            and all(a.metrics[n].tobytes() == b.metrics[n].tobytes() for n in a.metrics)
            and a.failures == b.failures)


@pytest.fixture(autouse=True)
def _cache(private_cache):
    return private_cache


# ------------------------------------------------------------------------------ engine
def test_metrics_match_the_rk4_closed_form_and_draws_numpys_philox_stream():
    r = sw.sweep(toy(), 25, seed=7, progress=False)
    # run j's k: Generator(Philox(key=(j, seed))).random() on [0.2, 2.0] (numpy's documented stream)
    k = np.array([0.2 + 1.8 * np.random.Generator(np.random.Philox(
        key=np.array([j, 7], dtype=np.uint64))).random() for j in range(25)])
    assert np.array_equal(r.params["k"], k)
    assert list(r.params) == ["k"] and list(r.metrics) == ["x_N", "log_x_N"]
    np.testing.assert_allclose(r.metrics["x_N"], closed_form(k, 1.0), rtol=1e-13)
    np.testing.assert_allclose(r.metrics["log_x_N"], np.log(closed_form(k, 1.0)), rtol=1e-12)
    assert r.failures == {} and r.runs == 25 and r.backend == "local"


def test_results_do_not_depend_on_chunking_or_threads():
    prob = toy()
    ref = sw.sweep(prob, 37, seed=3, progress=False)
    for chunk, threads in ((1, 1), (5, 2), (36, 0), (100, 1)):
        r = sw.sweep(prob, 37, seed=3, chunk=chunk, threads=threads, progress=False)
        assert same(r, ref), (chunk, threads)
    other = sw.sweep(prob, 37, seed=4, progress=False)
    assert not np.array_equal(other.params["k"], ref.params["k"])
    # run j's parameters are those of run j in any longer sweep (drawn from (j, seed) only)
    longer = sw.sweep(prob, 60, seed=3, progress=False)
    assert longer.params["k"][:37].tobytes() == ref.params["k"].tobytes()


def test_final_states_equal_simulate_monte_carlo_bitwise():
    """The sweep's compiled run and monte_carlo's CasADi map fold the same step: same bits."""
    prob = toy(metrics=False)
    r = sw.sweep(prob, 12, seed=1, progress=False)
    # the parameters drawn independently (numpy's Philox stream, as documented), not the sweep's
    k = np.array([0.2 + 1.8 * np.random.Generator(np.random.Philox(
        key=np.array([j, 1], dtype=np.uint64))).random() for j in range(12)])
    assert r.params["k"].tobytes() == k.tobytes()
    mc = monte_carlo(prob.step, prob.x0, prob.N, np.column_stack([k, np.full(12, 1.0)]),
                     state_names=["x"])
    assert mc.final[:, 0].tobytes() == r.metrics["x"].tobytes()
    np.testing.assert_allclose(r.metrics["x"], closed_form(k, 1.0), rtol=1e-13)


def test_grid_of_two_names_is_row_major_first_name_slowest():
    """Two grid names (3 x 2 points, 2 draws each): the first name varies slowest, so k and c
    are told apart from a column-major or a transposed ordering; each run's metric is the
    closed form at its own (k, c)."""
    prob = toy()
    r = sw.sweep(prob, 2, seed=0, grid={"k": [0.5, 1.0, 2.0], "c": [1.5, 3.0]}, progress=False)
    assert r.runs == 12 and sorted(r.params) == ["c", "k"]
    np.testing.assert_array_equal(r.params["k"], [0.5] * 4 + [1.0] * 4 + [2.0] * 4)
    np.testing.assert_array_equal(r.params["c"], [1.5, 1.5, 3.0, 3.0] * 3)
    np.testing.assert_allclose(r.metrics["x_N"], closed_form(r.params["k"], r.params["c"]),
                               rtol=1e-13)
    np.testing.assert_allclose(r.metrics["x_N"][[0, 2, 4, 6, 8, 10]],
                               closed_form([0.5, 0.5, 1.0, 1.0, 2.0, 2.0], np.array([1.5, 3.0] * 3)),
                               rtol=1e-13)
    # the other order of the names: c slowest
    q = sw.sweep(prob, 1, seed=0, grid={"c": [1.5, 3.0], "k": [0.5, 1.0, 2.0]}, progress=False)
    np.testing.assert_array_equal(q.params["c"], [1.5] * 3 + [3.0] * 3)
    np.testing.assert_array_equal(q.params["k"], [0.5, 1.0, 2.0] * 2)
    np.testing.assert_allclose(q.metrics["x_N"], closed_form([0.5, 1.0, 2.0] * 2,
                                                             np.array([1.5] * 3 + [3.0] * 3)), rtol=1e-13)


def test_grid_by_name_times_random_draws():
    prob = toy()
    r = sw.sweep(prob, 2, seed=0, grid={"c": [0.5, 1.5, 3.0]}, vary={"k": 1.0},
                 progress=False)
    assert r.runs == 6 and list(r.params) == ["c"]
    assert list(r.params["c"]) == [0.5, 0.5, 1.5, 1.5, 3.0, 3.0]
    np.testing.assert_allclose(r.metrics["x_N"], closed_form(1.0, r.params["c"]), rtol=1e-13)
    g = sw.sweep(prob, 2, seed=0, grid={"c": [0.5, 1.5]}, progress=False)   # k still drawn
    assert list(g.params) == ["c", "k"] and len(set(g.params["k"])) == 4


def test_failures_have_reasons_and_stay_out_of_the_statistics():
    prob = toy()
    # c ~ N(3, 4): x_N < 0 for some runs (log fails); k ~ N(0.5, 1): some k <= 0 are refused
    r = sw.sweep(prob, 200, seed=11, vary={"k": sw.Normal(0.5, 1.0), "c": sw.Normal(-1.0, 2.0)},
                 progress=False)
    k, c = r.params["k"], r.params["c"]
    refused = {j for j in range(200) if k[j] <= 0}
    assert refused and all("'k' drawn" in r.failures[j] and "positive" in r.failures[j]
                           for j in refused)
    x = closed_form(k, c)
    logfail = {j for j in range(200) if j not in refused and x[j] <= 0}
    assert logfail and all("log_x_N" in r.failures[j] for j in logfail)
    assert set(r.failures) == refused | logfail
    ok = np.array([j not in r.failures for j in range(200)])
    st = r.stats()["x_N"]
    assert st["mean"] == pytest.approx(x[ok].mean(), rel=1e-12)
    assert st["p95"] == pytest.approx(np.percentile(x[ok], 95), rel=1e-12)
    w = r.worst()
    assert w["run"] == int(np.flatnonzero(ok)[np.argmax(x[ok])]) and w["metric"] == "x_N"
    s = r.summary()
    assert s["failed"] == len(refused | logfail) and set(s) == {
        "runs", "seed", "backend", "workers", "wall_time_s", "failed", "metrics", "worst"}


def test_accumulators_keep_running_max_and_sum_in_the_compiled_step():
    x, xn, p = ca.SX.sym("x"), ca.SX.sym("xn"), ca.SX.sym("p", 2)
    base = toy(N=30)
    sig = ca.Function("s", [x, xn, p], [ca.vertcat(ca.fabs(xn - 1.8), 1)])
    acc = sw.with_accumulators(base.step, sig, ["max", "sum"])
    z = ca.SX.sym("z", 3)
    m = ca.Function("m", [z, p], [z[1], z[2]], ["z", "p"], ["dev_max", "steps"])
    prob = sw.SweepProblem("acc", acc, [2.0, 0.0, 0.0], 30, {"k": 0.5, "c": 1.0}, metrics=m,
                           vary={"k": sw.Uniform(0.2, 2.0)})
    r = sw.sweep(prob, 5, seed=2, progress=False)
    k = r.params["k"]
    z_ = -k[:, None] * H
    R = 1 + z_ + z_ ** 2 / 2 + z_ ** 3 / 6 + z_ ** 4 / 24
    traj = 1.0 + 1.0 * R ** np.arange(1, 31)          # x_1 .. x_30
    np.testing.assert_allclose(r.metrics["dev_max"], np.abs(traj - 1.8).max(axis=1), rtol=1e-12)
    assert list(r.metrics["steps"]) == [30.0] * 5


@pytest.mark.parametrize("vary,rule", [
    ({"k": sw.Uniform(2.0, 1.0)}, "LO <= HI"),
    ({"k": sw.Uniform(-1.0, 1.0)}, "domain (positive)"),
    ({"nope": sw.Uniform(0.0, 1.0)}, "unknown parameter"),
    ({"k": sw.Normal(1.0, -1.0)}, ">= 0"),
])
def test_bad_ranges_are_refused_by_name(vary, rule):
    with pytest.raises(ParameterError, match=re.escape(rule)):
        sw.make_plan(toy(), 10, 0, vary)
    with pytest.raises(ParameterError, match="runs"):
        sw.make_plan(toy(), 0, 0)


def test_csv_one_row_per_run_written_whole_and_never_overwritten(tmp_path):
    r = sw.sweep(toy(), 6, seed=5, vary={"c": sw.Normal(-2.0, 0.1)}, progress=False)
    out = r.to_csv(tmp_path / "mc.csv")
    rows = list(csv.reader(open(out)))
    assert rows[0] == ["run", "k", "c", "x_N", "log_x_N", "failure"] and len(rows) == 7
    assert [float(v) for v in rows[3][1:3]] == [r.params["k"][2], r.params["c"][2]]  # %.17g
    assert all("log_x_N" in row[-1] for row in rows[1:])              # x_N < 0: log fails
    with pytest.raises(GncError, match="pass force=True"):   # the Python API speaks Python
        r.to_csv(out)
    r.to_csv(out, force=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mc.csv"]   # no temporary left


def test_artefact_is_verified_by_its_digest():
    art = sw.build_artefact(toy(N=11))
    bad = sw.Artefact(art.cname, art.source + b"\n/* x */\n", art.digest, art.nx, art.n_p,
                      art.n_m)
    with pytest.raises(GncError, match="does not match its digest"):
        bad.load()


def test_local_cluster_of_two_processes_gives_the_same_bits():
    prob = toy()
    ref = sw.sweep(prob, 50, seed=9, progress=False)
    with sw.connect(workers=2) as (client, backend, n):
        assert backend == "dask-local" and n == 2
        r = sw.sweep(prob, 50, seed=9, client=client, chunk=7, backend=backend, workers=n,
                     progress=False)
    assert same(r, ref) and r.backend == "dask-local" and r.workers == 2


# ------------------------------------------------------------------------------ real dask processes
def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster(private_cache):
    """`dask scheduler` and two `dask worker` processes (no nanny: a killed worker stays dead)
    on 127.0.0.1, random free ports; always terminated."""
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, GNC_SYM_CACHE=str(private_cache))
    procs = []
    common = dict(env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                  start_new_session=True)
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host",
                                       "127.0.0.1", "--port", str(port), "--no-dashboard"],
                                      **common))
        for _ in range(2):
            procs.append(subprocess.Popen([sys.executable, "-m", "dask", "worker", addr,
                                           "--nthreads", "1", "--no-nanny", "--no-dashboard",
                                           "--host", "127.0.0.1"], **common))
        from distributed import Client

        deadline = time.monotonic() + 60
        while True:
            try:
                with Client(addr, timeout=2) as c:
                    c.wait_for_workers(2, timeout=30)
                break
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.3)
        yield addr, procs
    finally:
        for p in reversed(procs):              # workers first, then the scheduler
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=3)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def run_cli(args, cwd, env=None, timeout=300):
    return subprocess.run(["gnc-sym", *args], capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=timeout)


def test_scheduler_run_through_the_cli_is_bitwise_the_local_run(dask_cluster, tmp_path):
    addr, _ = dask_cluster
    common = ["montecarlo", "ship-waypoints", "--runs", "30", "--steps", "400", "--seed", "4",
              "--set", "U=4:6", "--chunk", "4"]
    d = run_cli([*common, "--scheduler", addr, "--out", "dask.csv", "--json"], tmp_path)
    assert d.returncode == 0, d.stderr
    loc = run_cli([*common, "--out", "local.csv", "--json"], tmp_path)
    assert loc.returncode == 0, loc.stderr
    assert (tmp_path / "dask.csv").read_bytes() == (tmp_path / "local.csv").read_bytes()
    jd, jl = json.loads(d.stdout)["montecarlo"], json.loads(loc.stdout)["montecarlo"]
    assert jd["backend"] == "dask" and jd["workers"] == 2 and jl["backend"] == "local"
    assert jd["metrics"] == jl["metrics"] and jd["worst"] == jl["worst"]
    assert d.stderr == ""                                 # no bar: stderr is not a terminal


def test_a_worker_killed_mid_sweep_has_its_chunks_rerun(dask_cluster):
    from distributed import Client

    addr, procs = dask_cluster
    prob = toy(N=150_000)                                # ~1 ms a run: the chunks take a while
    ref = sw.sweep(prob, 60, seed=21, progress=False)
    killed = []

    def kill_one(done, total):
        if not killed:
            assert done < total                           # work was still queued or running
            os.kill(procs[2].pid, signal.SIGKILL)
            killed.append(done)

    with Client(addr, timeout=5) as client:
        r = sw.sweep(prob, 60, seed=21, client=client, chunk=3, progress=False,
                     on_chunk=kill_one)
        assert procs[2].wait(timeout=10) == -signal.SIGKILL
        assert len(client.scheduler_info(n_workers=-1)["workers"]) == 1
    assert killed and same(r, ref)


# ------------------------------------------------------------------------------ CLI refusals
@pytest.mark.parametrize("args,rule", [
    (["--runs", "0"], "parameter 'runs'"),
    (["--runs", "5", "--set", "T=30:15"], "LO <= HI"),
    (["--runs", "5", "--set", "T=-1:15"], "domain (positive)"),
    (["--runs", "5", "--set", "K=-0.1:0.1"], "must not contain 0"),
    (["--runs", "5", "--set", "nope=1:2"], "unknown parameter"),
    (["--runs", "5", "--set", "T=a:b"], "LO:HI"),
    (["--runs", "5", "--workers", "0"], "parameter 'workers'"),
])
def test_cli_bad_input_is_one_line_exit_2_nothing_written(args, rule, tmp_path):
    p = run_cli(["montecarlo", "ship-waypoints", *args, "--out", "x.csv"], tmp_path)
    assert p.returncode == 2 and rule in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.csv").exists()


def test_cli_unknown_scenario_and_existing_output(tmp_path):
    p = run_cli(["montecarlo", "nope", "--runs", "3"], tmp_path)
    assert p.returncode == 2 and "uav-altitude" in p.stderr and "ship-waypoints" in p.stderr
    (tmp_path / "x.csv").write_text("keep")
    p = run_cli(["montecarlo", "ship-waypoints", "--runs", "3", "--out", "x.csv"], tmp_path)
    assert p.returncode == 2 and "--force" in p.stderr
    assert (tmp_path / "x.csv").read_text() == "keep"


def test_cli_unreachable_scheduler_is_refused_within_seconds(tmp_path):
    t0 = time.monotonic()
    p = run_cli(["montecarlo", "ship-waypoints", "--runs", "3", "--scheduler",
                 f"tcp://127.0.0.1:{_free_port()}", "--timeout", "1", "--out", "x.csv"],
                tmp_path)
    assert time.monotonic() - t0 < 20
    assert p.returncode == 2 and "not reachable within 1 s" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and not (tmp_path / "x.csv").exists()


def test_cli_without_dask_names_the_extra(monkeypatch, tmp_path, capsys):
    from gnc_sym import cli

    monkeypatch.setitem(sys.modules, "distributed", None)   # `import distributed` fails
    out = tmp_path / "x.csv"
    rc = cli.main(["montecarlo", "ship-waypoints", "--runs", "3", "--workers", "2",
                   "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "pip install 'gnc_sym[distributed]'" in err and not out.exists()
    # the core runs without Dask: the same study in this process
    rc = cli.main(["montecarlo", "ship-waypoints", "--runs", "3", "--steps", "50", "--json"])
    assert rc == 0 and json.loads(capsys.readouterr().out)["montecarlo"]["backend"] == "local"


def test_progress_bar_only_on_a_terminal_and_not_with_quiet(tmp_path):
    import fcntl
    import pty
    import select
    import struct
    import termios

    def on_pty(extra):
        master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
        env = dict(os.environ, GNC_SYM_PROGRESS_DELAY="0")
        p = subprocess.Popen(["gnc-sym", "montecarlo", "ship-waypoints", "--runs", "12",
                              "--steps", "100", "--chunk", "3", "--json", *extra],
                             stdout=subprocess.PIPE, stderr=slave, env=env, cwd=tmp_path)
        os.close(slave)
        seen = b""
        while select.select([master], [], [], 60)[0]:
            try:
                data = os.read(master, 65536)
            except OSError:
                break
            if not data:
                break
            seen += data
        p.communicate(timeout=60)
        os.close(master)
        return p.returncode, seen.decode(errors="replace")

    rc, seen = on_pty([])
    assert rc == 0 and "/12 [" in seen
    rc, seen = on_pty(["--quiet"])
    assert rc == 0 and "/12" not in seen


@pytest.mark.parametrize("extra", [[], ["--workers", "2"]])
def test_ctrl_c_stops_the_runs_and_writes_nothing(extra, tmp_path):
    p = subprocess.Popen(["gnc-sym", "montecarlo", "uav-altitude", "--steps", "300", "--runs",
                          "200000", "--out", "mc.csv", *extra], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(6)                       # started, compiled, running (~40 s CPU of runs)
        assert p.poll() is None
        p.send_signal(signal.SIGINT)
        _out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130 and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []   # neither the table nor a temporary file


# ------------------------------------------------------------------------------ scenarios
def test_uav_sweep_nominal_run_is_the_nominal_simulation():
    """Parameter names and order of the 2f sweep: held at nominal, the compiled fold's metrics
    equal those of gnc_sym.simulate.simulate (a different run structure) on the same loop."""
    from gnc_sym.derivations import sweep_scenarios as ss
    from gnc_sym.simulate import simulate

    prob = ss.uav_altitude(steps=300)
    assert {"m", "m_ctrl", "C_Dp_ctrl", "k1", "h_d", "V_ref"} <= set(prob.params)
    r = sw.sweep(prob, 1, vary={n: None for n in prob.vary}, progress=False)
    sim = simulate(prob.step, prob.x0, prob.N, params=list(prob.params.values()),
                   state_names=prob.state_names)
    fin = sim.final()
    Va = np.sqrt(fin["u"] ** 2 + fin["v"] ** 2 + fin["w"] ** 2)
    assert r.metrics["h_error"][0] == pytest.approx(fin["h"] - prob.params["h_d"], abs=1e-9)
    assert r.metrics["Va_error_abs"][0] == pytest.approx(abs(Va - prob.params["V_ref"]), abs=1e-9)
    # the default variation is 2f's: the controller model's parameters within +-20 %
    r = sw.sweep(prob, 20, seed=2, progress=False)
    for n, v in r.params.items():
        nom = prob.params[n]
        assert n.endswith("_ctrl") and np.all(np.abs(v / nom - 1) <= 0.2 + 1e-12)


def test_ship_sweep_metrics_match_the_simulated_mission():
    from gnc_sym.derivations import ship_scenarios as shs
    from gnc_sym.derivations import sweep_scenarios as ss

    prob = ss.ship_waypoints(steps=6000)
    r = sw.sweep(prob, 1, vary={"T": None, "K": None}, progress=False)
    ref = shs.simulate(steps=6000)           # the contract scenario, stored trajectory
    m = {n: float(v[0]) for n, v in r.metrics.items()}
    assert m["waypoints_reached"] == ref["waypoints_reached"]
    assert max(m["y_e_port_max"], m["y_e_starboard_max"]) == pytest.approx(
        ref["max_cross_track"], abs=1e-9)


def test_montecarlo_dask_bench_contract_on_a_small_study():
    from gnc_sym.derivations import sweep_scenarios as ss

    b = ss.bench_dask(steps=20, runs=64)
    assert b["steps"] == 20 and b["runs"] == 64 and b["bitwise_identical"]
    assert set(b["ns_per_step"]) == {"generated_c", "casadi_vm", "numpy_loop"}
    assert all(v > 0 for v in b["ns_per_step"].values())
    assert b["dask_2_workers"]["tasks"] >= 8 and 0 <= b["task_overhead_fraction"] < 1


def _gap(final, params):
    return {"gap": final["x"] - params["c"], "k_twice": 2 * params["k"]}


@pytest.mark.parametrize("compiled", [True, False])
def test_metrics_from_the_stored_final_state_in_numpy(compiled):
    import dataclasses

    prob = dataclasses.replace(toy(N=25, metrics=compiled), post=_gap,
                               post_names=["gap", "k_twice"], name=f"toypost{compiled}")
    r = sw.sweep(prob, 9, seed=8, vary={"c": sw.Uniform(-1.0, 1.0)}, progress=False)
    k, c = r.params["k"], r.params["c"]
    assert list(r.metrics) == (["x_N", "log_x_N"] if compiled else []) + ["gap", "k_twice"]
    np.testing.assert_allclose(r.metrics["gap"], closed_form(k, c, N=25) - c, rtol=1e-12)
    assert np.array_equal(r.metrics["k_twice"], 2 * k)
    again = sw.sweep(prob, 9, seed=8, vary={"c": sw.Uniform(-1.0, 1.0)}, chunk=2, progress=False)
    assert same(r, again)


def test_cli_grid_replaces_the_default_range_and_multiplies_the_runs(tmp_path):
    p = run_cli(["montecarlo", "ship-waypoints", "--runs", "2", "--steps", "300", "--grid",
                 "T=18,22,26", "--out", "g.csv"], tmp_path)
    assert p.returncode == 0, p.stderr
    rows = list(csv.DictReader(open(tmp_path / "g.csv")))
    assert [float(r["T"]) for r in rows] == [18, 18, 22, 22, 26, 26]
    assert len({r["K"] for r in rows}) == 6                    # K still drawn per run
    bad = run_cli(["montecarlo", "ship-waypoints", "--runs", "2", "--grid", "T=-1,2"], tmp_path)
    assert bad.returncode == 2 and "parameter 'T'" in bad.stderr


def test_the_horizon_is_a_run_time_value_one_artefact_for_any_N(private_cache):
    """Issue 9 for sweeps: the compiled chunk driver takes N at run time, so sweeps of one loop
    with two horizons share one artefact (one compile) and each matches the RK4 closed form."""
    x, p = ca.SX.sym("x"), ca.SX.sym("p", 2)
    f = ca.Function("f", [x, p], [-p[0] * (x - p[1])], ["x", "p"], ["xdot"])
    step = rk4_step(f, H, name="toy_step_any_N")
    xN, pp = ca.SX.sym("x"), ca.SX.sym("p", 2)
    m = ca.Function("toy_m", [xN, pp], [xN], ["x", "p"], ["x_N"])

    def problem(N):
        return sw.SweepProblem(name="toy_any_N", step=step, x0=[2.0], N=N,
                               params={"k": 0.5, "c": 1.0}, domains={"k": "positive", "c": "real"},
                               metrics=m, vary={"k": sw.Uniform(0.2, 2.0)}, state_names=["x"],
                               dt=H)
    a, b = sw.build_artefact(problem(17)), sw.build_artefact(problem(230))
    assert a.digest == b.digest
    for N in (17, 230):
        r = sw.sweep(problem(N), 5, seed=3, progress=False)
        np.testing.assert_allclose(r.metrics["x_N"], closed_form(r.params["k"], 1.0, N=N),
                                   rtol=1e-12)
