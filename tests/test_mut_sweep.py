"""gnc_sym.sweep: results, ranges, chunk sizes, accumulators and refusals against values worked
by hand (percentiles of small sets, the chunk formula, RK4 of a linear lag in closed form) -- the
survivors of its mutation session (docs/testing.md) turned into tests.
"""
import math

import casadi as ca
import numpy as np
import pytest

from gnc_sym import sweep as sw
from gnc_sym.errors import ParameterError
from gnc_sym.model import Model


def lag_model():
    m = Model("lagm")
    x = m.state("x", "m")
    k = m.param("k", 0.5, "1/s", domain="positive")
    c = m.param("c", 1.0, "m")
    m.set_dynamics(x=-k * (x - c))
    return m


def problem(**kw):
    kw.setdefault("metrics", lambda x, p: {"x_N": x["x"], "twice": 2 * x["x"]})
    return sw.SweepProblem(name=kw.pop("name", "lagp"), step=lag_model().step(0.1),
                           x0=kw.pop("x0", {"x": 2.0}), N=kw.pop("N", 10), **kw)


def result(**kw):
    d = dict(name="r", runs=5, seed=0, params={"k": np.array([1.0, 2.0, 3.0, 4.0, 5.0])},
             metrics={"e": np.array([10.0, 20.0, 30.0, 40.0, np.nan]),
                      "f": np.array([5.0, 4.0, 3.0, 2.0, 1.0])},
             failures={4: "drawn outside"}, worst_metric="e")
    d.update(kw)
    return sw.SweepResult(**d)


# ------------------------------------------------------------------------------ results
def test_stats_over_the_runs_that_flew_by_hand():
    s = result().stats()
    # e over runs 0..3 = 10, 20, 30, 40: p05 = 10 + 0.15 * 10 = 11.5, p50 = 25, p95 = 38.5
    assert s["e"] == pytest.approx({"mean": 25.0, "p05": 11.5, "p50": 25.0, "p95": 38.5,
                                    "max": 40.0})
    assert s["f"] == pytest.approx({"mean": 3.5, "p05": 2.15, "p50": 3.5, "p95": 4.85,
                                    "max": 5.0})
    assert result().ok.tolist() == [True, True, True, True, False]
    every = result(failures={j: "x" for j in range(5)})
    assert all(math.isnan(v) for v in every.stats()["e"].values())
    w = every.worst()
    assert w["run"] is None and w["metric"] == "e" and math.isnan(w["value"])


def test_worst_is_the_largest_of_the_runs_that_flew():
    w = result().worst()
    assert w["run"] == 3 and w["value"] == 40.0 and w["params"] == {"k": 4.0}
    assert w["metrics"] == {"e": 40.0, "f": 2.0}
    w = result(worst_metric="f").worst()
    assert w["run"] == 0 and w["value"] == 5.0
    # a failed run with the largest value is not the worst
    w = result(metrics={"e": np.array([1.0, 2.0, 3.0, 4.0, 99.0]), "f": np.zeros(5)}).worst()
    assert w["run"] == 3
    summ = result().summary()
    assert summ["failed"] == 1 and summ["runs"] == 5 and summ["worst"]["run"] == 3


def test_csv_has_one_row_per_run_and_the_failure(tmp_path):
    p = result().to_csv(tmp_path / "s.csv")
    rows = p.read_text().splitlines()
    assert rows[0] == "run,k,e,f,failure"
    assert rows[1] == "0,1,10,5," and rows[5] == "4,5,nan,1,drawn outside"
    assert len(rows) == 6
    with pytest.raises(Exception, match="exists"):
        result().to_csv(p)
    result(failures={}).to_csv(p, force=True)
    assert p.read_text().splitlines()[5] == "4,5,nan,1,"


# ------------------------------------------------------------------------------ ranges
def test_check_range_boundaries():
    assert sw.check_range("a", sw.Uniform(1, 1)) == sw.Uniform(1.0, 1.0)    # lo == hi: one value
    with pytest.raises(ParameterError, match="parameter 'a': range LO:HI needs LO <= HI"):
        sw.check_range("a", sw.Uniform(2.0, 1.0))
    assert sw.check_range("a", sw.Uniform(0.0, 1.0), "nonnegative").lo == 0.0
    with pytest.raises(ParameterError, match="range must lie in the parameter's domain \\(positive\\)"):
        sw.check_range("a", sw.Uniform(0.0, 1.0), "positive")
    with pytest.raises(ParameterError, match="parameter 'a': must be a finite number"):
        sw.check_range("a", sw.Uniform(1.0, math.inf), "positive")
    with pytest.raises(ParameterError, match="domain \\(positive\\)"):
        sw.check_range("a", sw.Uniform(-1.0, 1.0), "positive")
    with pytest.raises(ParameterError, match="must not contain 0"):
        sw.check_range("a", sw.Uniform(-1.0, 1.0), "nonzero")
    assert sw.check_range("a", sw.Uniform(-2.0, -1.0), "nonzero") == sw.Uniform(-2.0, -1.0)
    assert sw.check_range("a", sw.Uniform(1.0, 2.0), "nonzero") == sw.Uniform(1.0, 2.0)
    assert sw.check_range("a", sw.Normal(1.0, 0.0)) == sw.Normal(1.0, 0.0)     # std 0 allowed
    with pytest.raises(ParameterError, match="standard deviation must be >= 0"):
        sw.check_range("a", sw.Normal(1.0, -0.1))
    with pytest.raises(ParameterError, match="parameter 'a': must be > 0"):
        sw.check_range("a", sw.Normal(-1.0, 0.1), "positive")
    with pytest.raises(ParameterError, match="must be a Uniform or Normal"):
        sw.check_range("a", (1.0, 2.0))


def test_parse_range_and_the_distributions_by_hand():
    assert sw.parse_range("k", " 0.5:2 ") == sw.Uniform(0.5, 2.0)
    assert sw.parse_range("k", "3") == 3.0
    for bad in ("a:b", "1:", "x"):
        with pytest.raises(ParameterError, match="parameter 'k': must be LO:HI"):
            sw.parse_range("k", bad)
    np.testing.assert_allclose(sw.Uniform(1.0, 3.0).values(np.array([0.0, 0.25, 0.5])),
                               [1.0, 1.5, 2.0])
    np.testing.assert_allclose(sw.Normal(1.0, 2.0).values(np.array([-1.0, 0.5])), [-1.0, 2.0])
    assert sw.Uniform(0.5, 2.0).describe() == "0.5:2"
    assert sw.Normal(1.0, 0.25).describe() == "N(1, 0.25)"


# ------------------------------------------------------------------------------ sizes
def test_default_chunk_by_the_formula():
    # min(ceil(1 / run_s), ceil(runs / (4 workers)), 1000), at least 1
    assert sw.default_chunk(1000, 1, 0.01) == 100           # target 100 < balance 250
    assert sw.default_chunk(1000, 2, 0.001) == 125          # balance ceil(1000 / 8)
    assert sw.default_chunk(100000, 1, 1e-6) == 1000        # the cap
    assert sw.default_chunk(10, 1, None) == 3               # ceil(10 / 4)
    assert sw.default_chunk(1, 4, 10.0) == 1
    assert sw.default_chunk(9, 1, 0.4) == 3                 # target ceil(2.5) = 3, balance 3
    assert sw.default_chunk(40, 0, None) == 10              # workers 0 counts as 1


def test_run_cost_is_N_instructions_times_the_constant():
    p = problem(N=1000)
    n = p.step.n_instructions()
    assert sw.run_cost_s(p) == pytest.approx(1000 * n * 0.3e-9, rel=1e-12)



def test_run_cost_of_an_mx_step_counts_ten_per_instruction():
    """The docstring's rule for MX steps (call nodes are dearer: 10 instructions each): a stand-in
    problem with an MX step of a known instruction count."""
    import types

    import casadi as ca
    x = ca.MX.sym("x")
    g = ca.Function("g", [x], [ca.sin(x) * x])
    n = g.n_instructions()
    assert n > 1
    stand_in = types.SimpleNamespace(step=g, N=7)
    assert sw.run_cost_s(stand_in) == pytest.approx(7 * 10 * n * 0.3e-9, rel=1e-12)


# ------------------------------------------------------------------------------ accumulators
def test_with_accumulators_keeps_a_max_and_a_sum():
    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    step = ca.Function("s", [x, p], [p * x])
    xn = ca.SX.sym("xn")
    sig = ca.Function("g", [x, xn, p], [ca.vertcat(ca.fabs(xn - x), xn)])
    acc = sw.with_accumulators(step, sig, ["max", "sum"])
    z = ca.DM([1.0, 0.0, 0.0])
    for _ in range(3):
        z = acc(z, -2.0)
    # x: 1 -> -2 -> 4 -> -8; |dx| = 3, 6, 12 (max 12); sum of x_next = -2 + 4 - 8 = -6
    assert np.array(z).ravel().tolist() == [-8.0, 12.0, -6.0]
    assert acc.name() == "s_acc" and acc.name_in() == ["x", "p"]
    with pytest.raises(ParameterError, match="parameter 'how'"):
        sw.with_accumulators(step, sig, ["max"])
    with pytest.raises(ParameterError, match="parameter 'how'"):
        sw.with_accumulators(step, sig, ["max", "min"])


def test_problem_accumulators_and_x0_by_name():
    p = problem(accumulate={"peak": ("max", lambda x, xn, p: xn["x"])}, x0={"x": 2.0, "peak": 0.5},
                metrics=lambda x, p: {"peak": x["peak"]})
    assert p.state_names == ["x", "peak"] and p.x0.tolist() == [2.0, 0.5]
    assert p.metric_names == ["peak"] and p.param_names == ["k", "c"]
    q = problem(accumulate={"peak": ("max", lambda x, xn, p: xn["x"])})
    assert q.x0.tolist() == [2.0, 0.0]                       # an accumulator starts at 0
    assert q.units == {"k": "1/s", "c": "m", "x": "m"}
    r = problem(metrics=None)
    assert r.metric_names == ["x"] and r.compiled_metric_names == ["x"]
    assert problem(metrics=None, post=lambda f, p: {"y": f["x"]},
                   post_names=["y"]).metric_names == ["y"]


@pytest.mark.parametrize("kw, rule", [
    ({"N": 0}, "parameter 'N': must be an integer >= 1"),
    ({"N": True}, "parameter 'N'"),
    ({"params": [1.0]}, "parameter 'params'.*must be a dict by name"),
    ({"params": {"kk": 1.0}}, "parameter 'params'.*'kk' is not a parameter.*did you mean 'k'"),
    ({"domains": {"q": "positive"}}, "parameter 'domains'.*'q' is not a parameter"),
    ({"domains": {"c": "positive"}, "params": {"c": -1.0}}, "parameter 'c': must be > 0"),
    ({"vary": {"z": sw.Uniform(0, 1)}}, "parameter 'vary'.*'z' is not a parameter"),
    ({"accumulate": {"k": ("max", lambda x, xn, p: xn["x"])}}, "'k' is already a state or"),
    ({"accumulate": {"a": ("min", lambda x, xn, p: xn["x"])}}, "'a' must be \\('max' or 'sum'"),
    ({"accumulate": {"a": ("sum", lambda x, xn, p: ca.vertcat(xn["x"], xn["x"]))}},
     "signal 'a' must be a scalar expression"),
    ({"x0": [2.0]}, "parameter 'x0'.*must be a dict by name \\(the states: x\\)"),
    ({"x0": {}}, "parameter 'x0'.*no value for state 'x'"),
    ({"metrics": lambda x, p: {}}, "parameter 'metrics'.*non-empty dict"),
    ({"metrics": lambda x, p: {"v": ca.vertcat(x["x"], x["x"])}},
     "metric 'v' must be a scalar"),
])
def test_problem_refusals_name_the_argument(kw, rule):
    with pytest.raises(ParameterError, match=rule):
        problem(**kw)


def test_a_parameter_without_default_must_be_given():
    m = Model("nd")
    x = m.state("x")
    m.param("a", None)
    m.set_dynamics(x=-m.sym("a") * x)
    with pytest.raises(ParameterError, match="no value for parameter 'a' \\(it has no default\\)"):
        sw.SweepProblem("nd", m.step(0.1), {"x": 1.0}, 5)
    assert sw.SweepProblem("nd", m.step(0.1), {"x": 1.0}, 5, params={"a": 2.0}).params == {"a": 2.0}


# ------------------------------------------------------------------------------ plans and draws
def test_make_plan_refusals_and_held_values():
    p = problem(vary={"k": sw.Uniform(0.2, 2.0)})
    for seed in (-1, 2 ** 64, 1.0, True):
        with pytest.raises(ParameterError, match="parameter 'seed'"):
            sw.make_plan(p, 5, seed)
    sw.make_plan(p, 5, 2 ** 64 - 1)
    for runs in (0, 1.5, False):
        with pytest.raises(ParameterError, match="parameter 'runs'"):
            sw.make_plan(p, runs, 0)
    plan, total = sw.make_plan(p, 3, 0, vary={"c": 4.0})
    assert total == 3 and plan.nominal.tolist() == [0.5, 4.0] and len(plan.vary) == 1
    plan, total = sw.make_plan(p, 3, 0, vary={"k": None})        # the default variation removed
    assert plan.vary == () and total == 3
    plan, total = sw.make_plan(p, 2, 0, grid={"k": [1.0, 2.0, 3.0], "c": [0.0, 1.0]})
    assert total == 12 and plan.vary == ()                  # the grid replaces the variation
    with pytest.raises(ParameterError, match="parameter 'k': is on the grid"):
        sw.make_plan(p, 2, 0, vary={"k": sw.Uniform(1, 2)}, grid={"k": [1.0]})
    with pytest.raises(ParameterError, match="parameter 'q': unknown parameter"):
        sw.make_plan(p, 2, 0, grid={"q": [1.0]})
    with pytest.raises(ParameterError, match="parameter 'q': unknown parameter"):
        sw.make_plan(p, 2, 0, vary={"q": 1.0})
    with pytest.raises(ParameterError, match="parameter 'k': grid needs at least one value"):
        sw.make_plan(p, 2, 0, grid={"k": []})
    with pytest.raises(ParameterError, match="parameter 'k': must be > 0"):
        sw.make_plan(p, 2, 0, grid={"k": [1.0, 0.0]})


def test_grid_points_row_major_and_normal_draws_outside_the_domain_refused():
    p = problem()
    plan, total = sw.make_plan(p, 2, 0, grid={"k": [1.0, 2.0], "c": [5.0, 6.0, 7.0]})
    P, bad = sw.draw(plan, 0, total)
    assert P[:, 0].tolist() == [1.0] * 6 + [2.0] * 6
    assert P[:, 1].tolist() == [5.0, 5.0, 6.0, 6.0, 7.0, 7.0] * 2 and bad == {}
    P, _ = sw.draw(plan, 5, 3)                              # a chunk in the middle
    assert P.tolist() == [[1.0, 7.0], [2.0, 5.0], [2.0, 5.0]]
    # k ~ N(0, 1) on a positive parameter: about half the draws are refused, each by reason
    plan, total = sw.make_plan(problem(), 40, 3, vary={"k": sw.Normal(0.5, 1.0)})
    P, bad = sw.draw(plan, 0, total)
    neg = {j for j in range(40) if P[j, 0] <= 0}
    assert set(bad) == neg and 5 < len(neg) < 35
    j = min(neg)
    assert bad[j].startswith(f"parameter 'k' drawn {P[j, 0]:.6g}, outside its domain (positive)")
    # a Normal on a real parameter is never refused
    plan, _ = sw.make_plan(problem(), 40, 3, vary={"c": sw.Normal(0.0, 1.0)})
    assert sw.draw(plan, 0, 40)[1] == {}


def test_without_a_compiler_the_vm_sweep_warns_at_the_callers_line(monkeypatch):
    """The same numbers in the VM; the warning points at the line that called sweep()."""
    from gnc_sym import codegen

    p = problem(N=5)
    monkeypatch.setattr(sw.codegen, "find_compiler", lambda *a, **k: None)
    with pytest.warns(codegen.CodegenFallbackWarning, match="no C compiler") as rec:
        r = sw.sweep(p, 2, 0, grid={"k": [0.5, 1.0]}, progress=False)
    assert rec[0].filename == __file__
    assert r.backend == "local-vm"
    # x' = -k (x - c), RK4 of h = 0.1 over 5 steps from 2: c + (x0 - c) R(-k h)^5
    for j, k in enumerate([0.5, 0.5, 1.0, 1.0]):
        z = -k * 0.1
        R = 1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24
        assert r.metrics["x_N"][j] == pytest.approx(1.0 + R ** 5, rel=1e-13)
        assert r.metrics["twice"][j] == pytest.approx(2.0 * (1.0 + R ** 5), rel=1e-13)


def test_on_chunk_gets_the_runs_done_so_far_and_the_total(monkeypatch):
    """5 runs in chunks of 2 (VM, no compiler): on_chunk sees 2, 4, 5 of 5; the chunk size is
    recorded."""
    monkeypatch.setattr(sw.codegen, "find_compiler", lambda *a, **k: None)
    seen = []
    with pytest.warns(Warning, match="no C compiler"):
        r = sw.sweep(problem(N=2), 5, 0, chunk=2, progress=False,
                     on_chunk=lambda done, total: seen.append((done, total)))
    assert seen == [(2, 5), (4, 5), (5, 5)] and r.chunk == 2 and r.runs == 5


def test_vm_chunks_blank_the_runs_drawn_outside_the_domain(monkeypatch):
    """VM sweep, k ~ Normal(0.3, 0.5) on a positive k, chunks of 3 (seed 1 draws k < 0 for
    runs 0, 3 and 4: two in the second chunk): exactly those runs have NaN metrics and a
    failure; the others equal RK4 in closed form at their drawn k."""
    monkeypatch.setattr(sw.codegen, "find_compiler", lambda *a, **k: None)
    with pytest.warns(Warning, match="no C compiler"):
        r = sw.sweep(problem(N=5), 8, 1, vary={"k": sw.Normal(0.3, 0.5)}, chunk=3,
                     progress=False)
    k = r.params["k"]
    assert sorted(r.failures) == [0, 3, 4] and np.flatnonzero(k <= 0).tolist() == [0, 3, 4]
    for j in range(8):
        if k[j] <= 0:
            assert np.isnan(r.metrics["x_N"][j]) and np.isnan(r.metrics["twice"][j])
        else:
            z = -k[j] * 0.1
            R = 1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24
            assert r.metrics["x_N"][j] == pytest.approx(1.0 + R ** 5, rel=1e-13)


@pytest.mark.parametrize("chunk", [0, -1, 1.5, True])
def test_sweep_chunk_must_be_an_integer_of_at_least_one(chunk):
    with pytest.raises(ParameterError, match="parameter 'chunk': must be an integer >= 1"):
        sw.sweep(problem(), 3, 0, chunk=chunk, progress=False)


def test_connect_checks_its_arguments_before_connecting():
    pytest.importorskip("distributed")
    for w in (0, -1, 1.5, True):
        with pytest.raises(ParameterError, match="parameter 'workers': must be an integer >= 1"):
            sw.connect(workers=w)
    c = sw.connect(workers=2)                           # no cluster is started until entered
    assert (c.workers, c.timeout, c.client, c.cluster) == (2, 5.0, None, None)
    with pytest.raises(ParameterError, match="parameter 'scheduler': give --scheduler or "
                                             "--workers, not both"):
        sw.connect(scheduler="tcp://127.0.0.1:1", workers=1)
    for t in (0.0, -1.0, math.inf, "x"):
        with pytest.raises(ParameterError, match="parameter 'timeout'"):
            sw.connect(timeout=t)
    with sw.connect() as got:
        assert got == (None, "local", 1)


def test_check_size_estimate_by_the_formula():
    """seconds = total * run_s * 3 (measured) / min(workers, total, cores), static: x 1."""
    p = problem(N=100)
    plan, total = sw.make_plan(p, 10, 0)
    assert sw.check_size(p, plan, 10, 1, run_s=0.01) == pytest.approx(0.3, rel=1e-12)
    assert sw.check_size(p, plan, 1, 8, run_s=0.01) == pytest.approx(0.03, rel=1e-12)
    assert sw.check_size(p, plan, 10, 1) == pytest.approx(10 * sw.run_cost_s(p), rel=1e-12)


def test_check_size_memory_bound_by_hand(monkeypatch):
    """Stored per run: 1 swept parameter + 2 metrics + 1 final state = 4 doubles, twice
    (RESULT_COPIES): 1000 runs need 1000 * 4 * 8 * 2 = 64000 B; refused one byte below."""
    p = problem(N=100)
    plan, total = sw.make_plan(p, 1000, 0, vary={"k": sw.Uniform(0.4, 0.6)})
    assert total == 1000 and len(plan.columns) == 1
    monkeypatch.setenv("GNC_SYM_MEMORY", "64000")
    sw.check_size(p, plan, total, 1, run_s=1e-9)
    monkeypatch.setenv("GNC_SYM_MEMORY", "63999")
    with pytest.raises(ParameterError, match=r"parameter 'runs': 1e\+03 runs x 100 steps "
                                             r"\(4 stored values per run, 1 worker\(s\)"):
        sw.check_size(p, plan, total, 1, run_s=1e-9)


def test_distributions_are_values_frozen_and_hashable():
    """A checked range cannot change under the plan that holds it; equal ranges hash equal."""
    import dataclasses

    for d, field in ((sw.Uniform(0.5, 2.0), "lo"), (sw.Normal(0.0, 1.5), "std")):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(d, field, 3.0)
        assert hash(d) == hash(type(d)(*dataclasses.astuple(d))) and len({d, d}) == 1


def test_check_size_divides_the_time_by_the_runs_in_parallel(monkeypatch):
    """par = max(1, min(workers, total, cores)), cores = os.cpu_count() or 1 (patched here):
    10 runs of 0.01 s x safety 3 = 0.3 s, over 2 workers 0.15 s, over 8 workers on 4 cores
    0.075 s, and with the core count unknown (None) 0.3 s (one core assumed)."""
    p = problem(N=100)
    plan, _ = sw.make_plan(p, 10, 0)
    monkeypatch.setattr(sw.os, "cpu_count", lambda: 4)
    assert sw.check_size(p, plan, 10, 2, run_s=0.01) == pytest.approx(0.15, rel=1e-12)
    assert sw.check_size(p, plan, 10, 8, run_s=0.01) == pytest.approx(0.075, rel=1e-12)
    monkeypatch.setattr(sw.os, "cpu_count", lambda: None)
    assert sw.check_size(p, plan, 10, 8, run_s=0.01) == pytest.approx(0.3, rel=1e-12)


def test_connect_to_an_address_nobody_answers_is_refused_in_one_line():
    """Nothing listens on port 9 of this host: the client is refused by name (never a local
    cluster started instead)."""
    pytest.importorskip("distributed")
    from gnc_sym.errors import GncError

    with pytest.raises(GncError, match=r"scheduler 'tcp://127.0.0.1:9': not reachable within "
                                       r"0.5 s"):
        with sw.connect(scheduler="tcp://127.0.0.1:9", timeout=0.5):
            pass


def test_state_names_come_from_the_step_and_are_not_an_argument():
    """SweepProblem's state names are the named step's (read-only): the keyword is refused."""
    with pytest.raises(TypeError, match="state_names"):
        sw.SweepProblem(name="lagp", step=lag_model().step(0.1), x0={"x": 2.0}, N=10,
                        metrics=lambda x, p: {"x_N": x["x"]}, state_names=["y"])
    assert problem().state_names == ["x"]


def test_task_times_are_summed_from_zero_over_the_chunks(monkeypatch):
    """Local chunks run one after another inside the timed loop: their summed wall time task_s
    is positive and at most the sweep's wall time; the CPU time is summed apart from it."""
    seen = []
    real = sw.run_chunk

    def spy(*a, **k):
        out = real(*a, **k)
        seen.append(out[-1])
        return out
    monkeypatch.setattr(sw, "run_chunk", spy)
    r = sw.sweep(problem(N=2), 5, 0, chunk=2, progress=False)
    chunks = seen[-3:]            # the three chunks (2, 2, 1 runs), after the calibration's runs
    assert len(seen) >= 3
    assert r.task_s == pytest.approx(sum(w for w, _ in chunks), rel=0, abs=1e-12)
    assert r.task_cpu_s == pytest.approx(sum(c for _, c in chunks), rel=0, abs=1e-12)
    assert 0.0 < r.task_s <= r.wall_time_s
