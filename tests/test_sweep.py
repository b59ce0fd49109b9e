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
from gnc_sym.model import Model
from gnc_sym.simulate import monte_carlo

H = 0.1


def toy_model():
    """ẋ = −k (x − c), k > 0: the toy loop as a named Model."""
    m = Model("toy")
    x = m.state("x")
    k, c = m.param("k", 0.5, domain="positive"), m.param("c", 1.0)
    m.set_dynamics(x=-k * (x - c))
    return m


def toy(N=40, metrics=True, **kw):
    """ẋ = −k (x − c): RK4 gives x_N = c + (x0 − c) R(−k h)^N, R(z) = 1 + z + z²/2 + z³/6 + z⁴/24."""
    step = toy_model().step(H, name=f"toy_step_{N}")
    m = (lambda x, p: {"x_N": x["x"], "log_x_N": ca.log(x["x"])}) if metrics else None
    return sw.SweepProblem(name=kw.pop("name", f"toy{N}"), step=step, x0={"x": 2.0}, N=N,
                           params={"k": 0.5, "c": 1.0}, metrics=m,
                           vary={"k": sw.Uniform(0.2, 2.0)}, **kw)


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
    mc = monte_carlo(prob.named_step, {"x": 2.0}, prob.N, {"k": k, "c": 1.0})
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
    prob = sw.SweepProblem("acc", toy_model().step(H), {"x": 2.0}, 30, {"k": 0.5, "c": 1.0},
                           accumulate={"dev_max": ("max", lambda x, xn, p: ca.fabs(xn["x"] - 1.8)),
                                       "steps": ("sum", lambda x, xn, p: 1)},
                           metrics=lambda z, p: {"dev_max": z["dev_max"], "steps": z["steps"]},
                           vary={"k": sw.Uniform(0.2, 2.0)})
    assert prob.state_names == ["x", "dev_max", "steps"]
    r = sw.sweep(prob, 5, seed=2, progress=False)
    k = r.params["k"]
    z_ = -k[:, None] * H
    R = 1 + z_ + z_ ** 2 / 2 + z_ ** 3 / 6 + z_ ** 4 / 24
    traj = 1.0 + 1.0 * R ** np.arange(1, 31)          # x_1 .. x_30
    np.testing.assert_allclose(r.metrics["dev_max"], np.abs(traj - 1.8).max(axis=1), rtol=1e-12)
    assert list(r.metrics["steps"]) == [30.0] * 5
    # the low-level with_accumulators on the engine's (x, p) step gives the same bits
    x, xn, p = ca.SX.sym("x"), ca.SX.sym("xn"), ca.SX.sym("p", 2)
    sig = ca.Function("s", [x, xn, p], [ca.vertcat(ca.fabs(xn - 1.8), 1)])
    acc = sw.with_accumulators(toy_model().step(H).autonomous(), sig, ["max", "sum"])
    zz = np.array([2.0, 0.0, 0.0])
    for _ in range(30):
        zz = np.array(acc(zz, [k[0], 1.0])).ravel()
    assert zz[1] == pytest.approx(r.metrics["dev_max"][0], rel=1e-14)


def test_values_go_by_name_swapping_the_dict_changes_nothing():
    """Issue 21: params were used by position (a swapped dict gave a wrong result with no
    failure); now the order of the dicts is irrelevant and the result is the closed form."""
    a = sw.SweepProblem("ord1", toy_model().step(H), {"x": 2.0}, 40, {"k": 0.5, "c": 1.0},
                        metrics=lambda x, p: {"x_N": x["x"]})
    b = sw.SweepProblem("ord2", toy_model().step(H), {"x": 2.0}, 40, {"c": 1.0, "k": 0.5},
                        metrics=lambda x, p: {"x_N": x["x"]})
    ra, rb = (sw.sweep(q, 1, progress=False) for q in (a, b))
    assert ra.metrics["x_N"][0] == rb.metrics["x_N"][0]
    assert ra.metrics["x_N"][0] == pytest.approx(closed_form(0.5, 1.0), rel=1e-13)
    assert a.params == b.params == {"k": 0.5, "c": 1.0}       # in the order of p
    c = sw.SweepProblem("ord3", toy_model().step(H), {"x": 2.0}, 40)   # the model's defaults
    assert c.params == {"k": 0.5, "c": 1.0}


@pytest.mark.parametrize("kw,rule", [
    ({"params": {"kk": 1.0}}, "parameter 'params': SweepProblem 'bad': 'kk' is not a parameter "
                              "of 'toy'; did you mean 'k'?"),
    ({"params": [0.5, 1.0]}, "parameter 'params': SweepProblem 'bad': must be a dict by name"),
    ({"params": {"k": -1.0}}, "parameter 'k': must be > 0"),
    ({"x0": {}}, "parameter 'x0': SweepProblem 'bad': no value for state 'x'"),
    ({"x0": {"x": 1.0, "y": 2.0}}, "parameter 'x0': SweepProblem 'bad': 'y' is not a state"),
    ({"x0": [2.0]}, "parameter 'x0': SweepProblem 'bad': must be a dict by name"),
    ({"vary": {"q": sw.Uniform(0, 1)}}, "parameter 'vary': SweepProblem 'bad': 'q' is not a "
                                        "parameter"),
    ({"domains": {"kx": "positive"}}, "parameter 'domains'"),
    ({"metrics": lambda x, p: {"v": ca.vertcat(x["x"], x["x"])}}, "metric 'v' must be a scalar"),
    ({"metrics": (lambda s: ca.Function("m", [s], [s]))(ca.SX.sym("x"))},
     "parameter 'metrics': SweepProblem 'bad': must be a callable metrics(x, p)"),
    ({"accumulate": {"x": ("max", lambda x, xn, p: 1)}}, "'x' is already a state"),
    ({"accumulate": {"a": ("min", lambda x, xn, p: 1)}}, "must be ('max' or 'sum'"),
    ({"N": 0}, "parameter 'N': must be an integer >= 1"),
])
def test_constructor_refuses_each_trap_in_one_line_naming_it(kw, rule):
    args = dict(name="bad", step=toy_model().step(H), x0={"x": 2.0}, N=10)
    args.update(kw)
    with pytest.raises(ParameterError) as e:
        sw.SweepProblem(**args)
    assert rule in str(e.value) and "\n" not in str(e.value)


def test_a_bare_function_or_a_step_with_inputs_is_refused_by_name():
    x, p = ca.SX.sym("x"), ca.SX.sym("p", 2)
    f = ca.Function("f", [x, p], [-p[0] * x])
    with pytest.raises(ParameterError, match="parameter 'step'.*must be a named Step"):
        sw.SweepProblem("bare", f, {"x": 1.0}, 3)
    m = Model("open")
    xs = m.state("x")
    u = m.input("u")
    m.set_dynamics(x=u - xs)
    with pytest.raises(ParameterError, match=r"external inputs \['u'\]"):
        sw.SweepProblem("open", m.step(0.1), {"x": 1.0}, 3)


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
def dask_cluster(private_cache, tmp_path):
    """`dask scheduler` and two `dask worker` processes (no nanny: a killed worker stays dead)
    on 127.0.0.1, always terminated. The scheduler binds a port of its own choosing (``--port 0``)
    and writes its address to a scheduler file the workers read: no port is picked here and freed
    for someone else (a parallel test process) to take first."""
    sched_file = tmp_path / "scheduler.json"
    env = dict(os.environ, GNC_SYM_CACHE=str(private_cache))
    procs = []
    common = dict(env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                  start_new_session=True)
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host",
                                       "127.0.0.1", "--port", "0", "--no-dashboard",
                                       "--scheduler-file", str(sched_file)], **common))
        for _ in range(2):
            procs.append(subprocess.Popen([sys.executable, "-m", "dask", "worker",
                                           "--scheduler-file", str(sched_file),
                                           "--nthreads", "1", "--no-nanny", "--no-dashboard",
                                           "--host", "127.0.0.1"], **common))
        from distributed import Client

        deadline = time.monotonic() + 60
        while True:
            try:
                addr = json.loads(sched_file.read_text())["address"]
                with Client(addr, timeout=2) as c:
                    c.wait_for_workers(2, timeout=30)
                break
            except (OSError, TimeoutError, ValueError, KeyError):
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
def test_cli_bad_input_is_one_line_exit_2_nothing_written(args, rule, tmp_path, cli_here):
    p = cli_here(["montecarlo", "ship-waypoints", *args, "--out", "x.csv"])
    assert p.returncode == 2 and rule in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.csv").exists()


def test_cli_unknown_scenario_and_existing_output(tmp_path, cli_here):
    p = cli_here(["montecarlo", "nope", "--runs", "3"])
    assert p.returncode == 2 and "uav-altitude" in p.stderr and "ship-waypoints" in p.stderr
    (tmp_path / "x.csv").write_text("keep")
    p = cli_here(["montecarlo", "ship-waypoints", "--runs", "3", "--out", "x.csv"])
    assert p.returncode == 2 and "--force" in p.stderr
    assert (tmp_path / "x.csv").read_text() == "keep"


def test_cli_unreachable_scheduler_is_refused_within_seconds(tmp_path, cli_here):
    # the refusal states the --timeout it applied; no wall-clock assertion (a loaded machine
    # takes longer to start Python): a hang would be pytest-timeout's, by name
    p = cli_here(["montecarlo", "ship-waypoints", "--runs", "3", "--scheduler",
                  f"tcp://127.0.0.1:{_free_port()}", "--timeout", "1", "--out", "x.csv"])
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
    """SIGINT once the runs are under way: the progress bar (on a terminal, shown at once) has
    counted a chunk. Waiting for that event, not for a number of seconds, keeps the test
    independent of the machine's load (a SIGINT during Python's start-up is another story).
    The run is long on purpose: --force-large, or a loaded machine's estimate refuses it."""
    import fcntl
    import pty
    import select
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    env = dict(os.environ, GNC_SYM_PROGRESS_DELAY="0")
    # a loaded machine starves the local cluster's event loops: Dask's 30 s comm timeouts then
    # drop the scheduler ("connection lost") before any chunk is counted; this test is about Ctrl-C
    env.update(DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT="600s",
               DASK_DISTRIBUTED__COMM__TIMEOUTS__TCP="600s")
    p = subprocess.Popen(["gnc-sym", "montecarlo", "uav-altitude", "--steps", "300", "--runs",
                          "200000", "--chunk", "50", "--out", "mc.csv", "--force-large",
                          *extra], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=slave, text=True, env=env)
    os.close(slave)
    seen = b""
    try:
        while p.poll() is None and not re.search(rb"[1-9][0-9]*/200000", seen):
            if select.select([master], [], [], 1.0)[0]:
                try:
                    seen += os.read(master, 65536)
                except OSError:
                    break
        assert p.poll() is None, seen.decode(errors="replace")
        p.send_signal(signal.SIGINT)
        while True:                         # drain the terminal until the process has gone
            if select.select([master], [], [], 1.0)[0]:
                try:
                    data = os.read(master, 65536)
                except OSError:
                    break
                if not data:
                    break
                seen += data
            elif p.poll() is not None:
                break
        p.communicate()
    finally:
        os.close(master)
        if p.poll() is None:
            p.kill()
            p.wait()
    err = seen.decode(errors="replace")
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
    sim = simulate(prob.named_step, dict(zip(prob.state_names, prob.x0)), prob.N,
                   params=prob.params)
    fin = sim.final()
    Va = np.sqrt(fin["u"] ** 2 + fin["v"] ** 2 + fin["w"] ** 2)
    assert r.metrics["h_error"][0] == pytest.approx(fin["h"] - prob.params["h_d"], abs=1e-9)
    assert r.metrics["Va_error_abs"][0] == pytest.approx(abs(Va - prob.params["V_ref"]), abs=1e-9)
    # the default variation is 2f's: the controller model's parameters within +-20 %
    r = sw.sweep(prob, 20, seed=2, progress=False)
    for n, v in r.params.items():
        nom = prob.params[n]
        assert n.endswith("_ctrl") and np.all(np.abs(v / nom - 1) <= 0.2 + 1e-12)


@pytest.mark.slow
def test_sweep_and_simulate_run_one_driver_bit_for_bit():
    """The sweep's artefact carries gnc_sym.simulate's own run driver (its Monte Carlo entry with
    the metrics after N steps): the nominal run's final height, through the metric
    h_error = h - h_d, is exactly simulate's, and monte_carlo's final state is simulate's."""
    from gnc_sym import simulate as sm
    from gnc_sym.derivations import sweep_scenarios as ss

    prob = ss.uav_altitude(steps=200)
    assert b"_mc(long long M" in sw.build_artefact(prob).source
    r = sw.sweep(prob, 1, vary={n: None for n in prob.vary}, progress=False)
    pv = np.array(list(prob.params.values()))
    run = sm.simulate(prob.step, prob.x0, prob.N, params=pv, state_names=prob.state_names)
    assert run.backend == "c"
    assert r.metrics["h_error"][0] == run.final()["h"] - prob.params["h_d"]
    mc = sm.monte_carlo(prob.step, prob.x0, prob.N, pv[None, :], state_names=prob.state_names)
    assert np.array_equal(mc.final[0], run.x[-1])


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
    prob = toy(N=25, metrics=compiled, post=_gap, post_names=["gap", "k_twice"],
               name=f"toypost{compiled}")
    r = sw.sweep(prob, 9, seed=8, vary={"c": sw.Uniform(-1.0, 1.0)}, progress=False)
    k, c = r.params["k"], r.params["c"]
    assert list(r.metrics) == (["x_N", "log_x_N"] if compiled else []) + ["gap", "k_twice"]
    np.testing.assert_allclose(r.metrics["gap"], closed_form(k, c, N=25) - c, rtol=1e-12)
    assert np.array_equal(r.metrics["k_twice"], 2 * k)
    again = sw.sweep(prob, 9, seed=8, vary={"c": sw.Uniform(-1.0, 1.0)}, chunk=2, progress=False)
    assert same(r, again)


def test_cli_grid_replaces_the_default_range_and_multiplies_the_runs(tmp_path, cli_here):
    p = cli_here(["montecarlo", "ship-waypoints", "--runs", "2", "--steps", "300", "--grid",
                  "T=18,22,26", "--out", "g.csv"])
    assert p.returncode == 0, p.stderr
    rows = list(csv.DictReader(open(tmp_path / "g.csv")))
    assert [float(r["T"]) for r in rows] == [18, 18, 22, 22, 26, 26]
    assert len({r["K"] for r in rows}) == 6                    # K still drawn per run
    bad = cli_here(["montecarlo", "ship-waypoints", "--runs", "2", "--grid", "T=-1,2"])
    assert bad.returncode == 2 and "parameter 'T'" in bad.stderr


def test_the_horizon_is_a_run_time_value_one_artefact_for_any_N(private_cache):
    """Issue 9 for sweeps: the compiled chunk driver takes N at run time, so sweeps of one loop
    with two horizons share one artefact (one compile) and each matches the RK4 closed form."""
    step = toy_model().step(H, name="toy_step_any_N")

    def problem(N):
        return sw.SweepProblem(name="toy_any_N", step=step, x0={"x": 2.0}, N=N,
                               params={"k": 0.5, "c": 1.0},
                               metrics=lambda x, p: {"x_N": x["x"]},
                               vary={"k": sw.Uniform(0.2, 2.0)})
    a, b = sw.build_artefact(problem(17)), sw.build_artefact(problem(230))
    assert a.digest == b.digest
    for N in (17, 230):
        r = sw.sweep(problem(N), 5, seed=3, progress=False)
        np.testing.assert_allclose(r.metrics["x_N"], closed_form(r.params["k"], 1.0, N=N),
                                   rtol=1e-12)


# ------------------------------------------------------------------------------ lost Dask parts
# (issue 23, class 6): one line saying what was lost and how many runs finished

def test_lost_scheduler_is_one_failure_with_the_finished_runs(dask_cluster):
    from distributed import Client

    addr, procs = dask_cluster
    prob = toy(N=150_000)
    ref = sw.sweep(prob, 60, seed=21, progress=False)
    killed = []

    def kill_scheduler(done, total):
        if not killed:
            os.kill(procs[0].pid, signal.SIGKILL)
            killed.append(done)

    client = Client(addr, timeout=5)
    try:
        with pytest.raises(sw.DistributedFailure, match="scheduler was lost") as e:
            sw.sweep(prob, 60, seed=21, client=client, chunk=3, progress=False,
                     on_chunk=kill_scheduler)
    finally:
        try:
            client.close(timeout=2)
        except Exception:
            pass
    f = e.value
    assert 3 <= f.done < 60 and f.total == 60 and f"{f.done} of 60 runs" in str(f)
    part = f.partial
    ok = ~np.isnan(part.metrics["x_N"])
    assert ok.sum() == f.done
    # the finished runs are the local run's, bit for bit; the others are marked "not run"
    assert part.metrics["x_N"][ok].tobytes() == ref.metrics["x_N"][ok].tobytes()
    assert all(part.failures[j].startswith("not run") for j in np.flatnonzero(~ok))


def test_every_worker_lost_stops_instead_of_waiting(dask_cluster, monkeypatch):
    from distributed import Client

    addr, procs = dask_cluster
    monkeypatch.setattr(sw, "NO_WORKER_S", 2.0)
    prob = toy(N=150_000)

    def kill_workers(done, total):
        for p in procs[1:]:
            if p.poll() is None:
                os.kill(p.pid, signal.SIGKILL)

    with Client(addr, timeout=5) as client:
        with pytest.raises(sw.DistributedFailure, match="worker") as e:
            sw.sweep(prob, 60, seed=21, client=client, chunk=3, progress=False,
                     on_chunk=kill_workers)
    assert 0 < e.value.done < 60


@pytest.mark.parametrize("args,rule", [
    (["--timeout", "inf"], "'timeout'"), (["--timeout", "nan"], "'timeout'"),
    (["--timeout", "-1"], "'timeout'"), (["--timeout", "1e9"], "'timeout'"),
    (["--grid", "T=1,,2"], "empty value"), (["--grid", "T=1,2,"], "empty value"),
    (["--scheduler", "ucx://127.0.0.1:1"], "'scheduler'"),
    (["--scheduler", "tls://127.0.0.1:1"], "'scheduler'"),
    (["--scheduler", "nope://x"], "unknown address scheme"),
    (["--workers", "1000"], "'workers'"),
    (["--runs", "1000000000"], "half the memory"),
    (["--runs", "1", "--steps", "1000000000000"], "the limit is"),
])
def test_cli_dask_and_size_refusals(args, rule, tmp_path, cli_here):
    a = ["--runs", "5", *args] if "--runs" not in args else list(args)
    p = cli_here(["montecarlo", "ship-waypoints", *a, "--out", "x.csv"])
    assert p.returncode == 2 and rule in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "internal error" not in p.stderr
    assert not (tmp_path / "x.csv").exists()


def test_force_large_lifts_the_time_limit_not_the_memory_one(tmp_path, cli_here):
    env = dict(GNC_SYM_TIME_LIMIT="1e-9")
    p = cli_here(["montecarlo", "ship-waypoints", "--runs", "2", "--steps", "50"], env=env)
    assert p.returncode == 2 and "--force-large" in p.stderr
    p = cli_here(["montecarlo", "ship-waypoints", "--runs", "2", "--steps", "50",
                  "--force-large", "--json"], env=env)
    assert p.returncode == 0, p.stderr
    env["GNC_SYM_MEMORY"] = "1000"
    p = cli_here(["montecarlo", "ship-waypoints", "--runs", "200", "--steps", "50",
                  "--force-large"], env=env)
    assert p.returncode == 2 and "half the memory" in p.stderr


GRID32 = "U=" + ",".join(f"{3 + 0.1 * i:.1f}" for i in range(32))


@pytest.mark.parametrize("args,what", [
    (["--runs", "1", "--steps", "1000000000"], "1 runs x 1e+09 steps"),
    (["--runs", "1000", "--grid", GRID32], "3.2e+04 runs x 2e+04 steps"),
])
def test_long_runs_are_refused_in_one_line_with_estimate_and_limit(args, what, tmp_path,
                                                                   cli_here):
    """The issue's hangs (a billion steps; a 32-value grid x 1000 runs) are refused before any
    run, in one line naming the parameters, with the estimate and the limit; --force-large
    lifts the time refusal (checked with a refused memory budget, so that nothing runs)."""
    env = dict(GNC_SYM_TIME_LIMIT="2")
    p = cli_here(["montecarlo", "ship-waypoints", *args, "--out", "x.csv"], env=env)
    line = p.stderr.strip()
    assert p.returncode == 2 and len(line.splitlines()) == 1, p.stderr
    assert "'runs" in line and "steps'" in line and what in line, line
    assert "would take about" in line and "the limit is 2 s" in line, line
    assert "internal error" not in line and not (tmp_path / "x.csv").exists()
    # --force-large lifts that refusal but not the memory one
    env["GNC_SYM_MEMORY"] = "10"           # bytes: even one run's stored values exceed it
    p = cli_here(["montecarlo", "ship-waypoints", *args, "--force-large"], env=env)
    assert p.returncode == 2 and "half the memory" in p.stderr and "would take" not in p.stderr


def test_python_sweep_refuses_what_the_cli_refuses(monkeypatch):
    """sweep() itself checks, before any work: a billion steps is refused by time (lifted by
    force_large=True), the stored results beyond the budget by memory (never lifted)."""
    ran = []
    monkeypatch.setenv("GNC_SYM_TIME_LIMIT", "2")
    monkeypatch.setattr(sw, "build_artefact", lambda *a: ran.append("built"))
    with pytest.raises(ParameterError, match=r"'runs, steps'.*would take about .*the limit "
                                             r"is 2 s .*force_large=True"):
        sw.sweep(toy(N=10 ** 10), 1, progress=False, on_chunk=lambda *a: ran.append(a))
    with pytest.raises(ParameterError, match=r"'runs, grid, steps'.*3.2e\+04 runs"):
        sw.sweep(toy(N=200_000), 1000, grid={"c": list(np.linspace(1, 2, 32))}, progress=False)
    monkeypatch.setenv("GNC_SYM_MEMORY", "1000")
    with pytest.raises(ParameterError, match="half the memory"):
        sw.sweep(toy(N=10 ** 9), 200, progress=False, force_large=True)
    assert ran == []          # refused before building anything or running


def test_the_time_check_uses_one_run_measured_on_the_artefact(monkeypatch):
    """A sweep the static estimate lets through is refused on the calibrated cost of a run
    (measured on the loaded artefact, before any run); force_large=True lifts it."""
    calls, ran = [], []

    def slow(problem, plan, art):
        calls.append((art is not None and art.load() is not None, plan.N))
        return 1e4                                     # s per run, as if measured

    monkeypatch.setenv("GNC_SYM_TIME_LIMIT", "60")
    monkeypatch.setattr(sw, "calibrate_run_s", slow)
    prob = toy()
    # 3 runs x 1e4 s x safety 3 on one thread = 9e4 s = 25 h
    with pytest.raises(ParameterError, match=r"measured 1e\+04 s per run x safety 3\) would "
                                             r"take about 25 h; the limit is 60 s"):
        sw.sweep(prob, 3, threads=1, progress=False, on_chunk=lambda *a: ran.append(a))
    assert ran == [] and calls == [(True, prob.N)]
    r = sw.sweep(prob, 3, threads=1, progress=False, force_large=True)
    np.testing.assert_allclose(r.metrics["x_N"], closed_form(r.params["k"], 1.0), rtol=1e-13)


def test_calibration_flies_the_artefact_no_longer_than_the_run():
    """calibrate_run_s measures a run of at most N steps (here N = 3: the whole run) and
    reports a positive, finite CPU time; the sweep's results are untouched by it."""
    prob = toy(N=3)
    plan, total = sw.make_plan(prob, 4, 0)
    t = sw.calibrate_run_s(prob, plan, sw.build_artefact(prob))
    assert 0 < t < 60 and np.isfinite(t)
    r = sw.sweep(prob, 4, seed=0, progress=False)
    np.testing.assert_allclose(r.metrics["x_N"], closed_form(r.params["k"], 1.0, N=3),
                               rtol=1e-13)


def test_a_recovered_local_cluster_run_prints_no_dask_errors(capfd):
    """A worker of a LocalCluster killed mid-sweep: the sweep recovers (Dask reruns the chunks)
    and stderr carries none of Dask's ERROR lines or tracebacks about the lost worker."""
    prob = toy(N=150_000)
    ref = sw.sweep(prob, 40, seed=3, progress=False)
    capfd.readouterr()
    killed = []
    with sw.connect(workers=2, timeout=30) as (client, backend, n):
        pids = list(client.run(os.getpid).values())

        def kill_one(done, total):
            if not killed:
                os.kill(pids[0], signal.SIGKILL)
                killed.append(done)
        r = sw.sweep(prob, 40, seed=3, client=client, chunk=2, progress=False,
                     on_chunk=kill_one)
    err = capfd.readouterr().err
    assert killed and same(r, ref)
    assert "ERROR" not in err and "Traceback" not in err, err[:2000]


def test_partial_results_go_to_a_file_marked_partial_only_with_out(tmp_path):
    """The CLI's handling of a stopped sweep: the finished runs of DistributedFailure.partial are
    written atomically to FILE.partial.csv (never FILE.csv), the others marked "not run"."""
    from types import SimpleNamespace

    from gnc_sym.derivations import cli_montecarlo as cm

    res = sw.sweep(toy(), 6, seed=1, progress=False)
    res.failures.update({j: "not run (Dask worker(s) were lost)" for j in (4, 5)})
    e = sw.DistributedFailure("Dask worker(s) were lost", 4, 6)
    e.partial = res
    assert cm._save_partial(e, SimpleNamespace(out=None, force=False)) == ""
    out = tmp_path / "mc.csv"
    msg = cm._save_partial(e, SimpleNamespace(out=str(out), force=False))
    part = tmp_path / "mc.partial.csv"
    assert not out.exists() and part.exists() and str(part) in msg and "(partial)" in msg
    rows = list(csv.DictReader(part.open()))
    assert len(rows) == 6 and [r["failure"].startswith("not run") for r in rows] == \
        [False] * 4 + [True] * 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mc.partial.csv"]   # no temporary
