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


# ------------------------------------------------------------------------------ remote runs, faked
# The Dask paths (scatter, submit, the poll loop, the classification of what was lost, connect)
# against stand-ins that follow distributed's documented behaviour, so that they run in a second
# and need no cluster: `scheduler_info(n_workers)` lists islice(workers, n) with -1 for all
# (distributed.Scheduler.identity), `as_completed(...).next_batch(block=False)` returns the
# futures finished since the last call, `nthreads()` asks the scheduler. (Test names avoid the
# words the mutation session's -k filter drops.)

import itertools
import logging
import types


class Clock:
    """A clock that only moves when the code under test sleeps (exact binary steps)."""

    def __init__(self, t=0.0, limit=100.0):
        self.t, self.limit = t, limit

    def monotonic(self):
        return self.t

    def sleep(self, dt):
        self.t += dt
        if self.t > self.limit:
            raise AssertionError(f"the poll loop never stopped (t = {self.t})")


class Future:
    def __init__(self, remote, fn, args, index):
        self.remote, self.fn, self.args, self.index = remote, fn, args, index

    def result(self):
        exc = self.remote.fail.get(self.index)
        if exc is not None:
            raise exc
        return self.fn(*[a[1] if isinstance(a, tuple) and a[:1] == ("scattered",) else a
                         for a in self.args])


class AsCompleted:
    """distributed.as_completed: next_batch(block=False) gives what finished, here one future
    per call whenever the remote says it is ready."""

    def __init__(self, futures):
        self.left = list(futures)

    def is_empty(self):
        return not self.left

    def next_batch(self, block=True):
        assert block is False                 # the loop polls; it must never block
        if not self.left[0].remote.ready():
            return []
        return [self.left.pop(0)]


class Remote:
    """Stands in for distributed.Client."""

    def __init__(self, n=2, fail=None, counts=None, ready=None, status="running",
                 scatter_error=None, nthreads_error=None):
        self.n, self.fail, self.status = n, dict(fail or {}), status
        self.counts = list(counts or [])           # worker counts nthreads() answers in turn
        self.ready = ready or (lambda: True)
        self.scatter_error, self.nthreads_error = scatter_error, nthreads_error
        self.scattered, self.submitted, self.cancelled, self.asked = [], [], [], []

    def scheduler_info(self, n_workers=-1):
        ws = {f"tcp://127.0.0.1:{4000 + i}": {"nthreads": 1} for i in range(self.n)}
        n = len(ws) if n_workers == -1 else n_workers
        return {"workers": dict(itertools.islice(ws.items(), n))}

    def nthreads(self):
        err = self.nthreads_error(len(self.asked)) if self.nthreads_error else None
        n = self.counts.pop(0) if self.counts else self.n
        self.asked.append(n)
        if err is not None:
            raise err
        return {f"tcp://127.0.0.1:{4000 + i}": 1 for i in range(n)}

    def scatter(self, data, broadcast=False, hash=True, timeout=None):
        self.scattered.append({"data": data, "broadcast": broadcast, "hash": hash,
                               "timeout": timeout})
        if self.scatter_error is not None:
            raise self.scatter_error
        return ("scattered", data)

    def submit(self, fn, *args, pure=True):
        self.submitted.append((fn, args[2:], pure))
        return Future(self, fn, args, len(self.submitted) - 1)

    def cancel(self, futures, force=False):
        self.cancelled.append((len(futures), force))


@pytest.fixture
def remote(monkeypatch):
    distributed = pytest.importorskip("distributed")
    monkeypatch.setattr(distributed, "as_completed", AsCompleted)
    return Remote


def chunk_result(s, c):
    """What run_chunk returns for runs s..s+c-1: one metric equal to the run index."""
    return (s, np.zeros((c, 0)), np.arange(s, s + c, dtype=float)[:, None], np.zeros(c, np.intc),
            {}, (0.0, 0.0))


def vary_problem(N=10):
    return problem(N=N, vary={"k": sw.Uniform(0.2, 2.0)})


def test_remote_chunks_are_the_local_runs_bit_for_bit_and_sent_once_each(remote):
    """7 runs in chunks of 2 on a remote pool of 3: the same bits as the local sweep; the
    artefact and the plan are scattered once each to every worker under a fresh key
    (broadcast, hash=False, the scatter timeout), each chunk is one impure task of run_chunk,
    the plan runs one thread per task, and the record says dask with 3 workers."""
    prob = vary_problem()
    ref = sw.sweep(prob, 7, seed=3, progress=False)
    rem = remote(n=3)
    seen = []
    r = sw.sweep(prob, 7, seed=3, client=rem, chunk=2, progress=False,
                 on_chunk=lambda d, t: seen.append((d, t)))
    for n in ref.metrics:
        assert r.metrics[n].tobytes() == ref.metrics[n].tobytes()
    assert r.params["k"].tobytes() == ref.params["k"].tobytes() and r.failures == {}
    assert (r.backend, r.workers, r.chunk, r.digest) == ("dask", 3, 2, ref.digest)
    assert seen == [(2, 7), (4, 7), (6, 7), (7, 7)]
    assert [(type(s["data"]).__name__, s["broadcast"], s["hash"], s["timeout"])
            for s in rem.scattered] == [("Artefact", True, False, 120.0),
                                        ("_Plan", True, False, 120.0)]
    assert rem.scattered[1]["data"].threads == 1
    assert rem.submitted == [(sw.run_chunk, (s, c), False) for s, c in
                             ((0, 2), (2, 2), (4, 2), (6, 1))]
    assert rem.cancelled == []
    # the workers given as a label win over the scheduler's count; threads given are kept
    r = sw.sweep(prob, 7, seed=3, client=remote(n=3), chunk=7, workers=5, threads=2,
                 backend="dask-local", progress=False)
    assert (r.backend, r.workers) == ("dask-local", 5)


def test_remote_sweep_time_check_counts_the_pool_and_local_threads(remote, monkeypatch):
    """check_size gets the runs in parallel: the remote pool's size (3), the local threads
    asked for (2), else every core (4 patched), else 1 when the count is unknown."""
    got = []
    real = sw.check_size

    def spy(problem, plan, total, workers=1, force_large=False, run_s=None):
        got.append(workers)
        return real(problem, plan, total, workers, force_large, run_s)
    monkeypatch.setattr(sw, "check_size", spy)
    prob = problem(N=2)
    sw.sweep(prob, 4, client=remote(n=3), progress=False)
    sw.sweep(prob, 4, threads=2, progress=False)
    monkeypatch.setattr(sw.os, "cpu_count", lambda: 4)
    sw.sweep(prob, 4, progress=False)
    monkeypatch.setattr(sw.os, "cpu_count", lambda: None)
    sw.sweep(prob, 4, progress=False)
    assert got == [3, 3, 2, 2, 4, 4, 1, 1]      # the static check, then the calibrated one


@pytest.mark.parametrize("exc, what", [
    ("killed", "a worker died while running a chunk (2 worker(s) left)"),
    ("cancelled", "Dask worker(s) were lost (2 worker(s) left)"),
    ("commclosed", "Dask worker(s) were lost (2 worker(s) left)"),
    ("oserror", "Dask worker(s) were lost (2 worker(s) left)"),
], ids=["killed", "cancelled", "commclosed", "oserror"])
def test_a_chunk_lost_remotely_stops_with_the_finished_runs(remote, exc, what):
    """The third of four chunks (2, 2, 2, 1 runs) is lost: one DistributedFailure naming what
    was lost, the 4 runs finished of 7; the partial result holds runs 0-3 as the local run
    and marks exactly runs 4-6 "not run"; every task is cancelled (force)."""
    from distributed import CancelledError
    from distributed.comm.core import CommClosedError
    from distributed.scheduler import KilledWorker

    e = {"killed": KilledWorker("run_chunk-2", types.SimpleNamespace(address="tcp://w"), 3),
         "cancelled": CancelledError("run_chunk-2"),
         "commclosed": CommClosedError("in <TCP>: Stream is closed"),
         "oserror": OSError("connection reset")}[exc]
    prob = vary_problem()
    ref = sw.sweep(prob, 7, seed=3, progress=False)
    rem = remote(n=2, fail={2: e})
    with pytest.raises(sw.DistributedFailure) as info:
        sw.sweep(prob, 7, seed=3, client=rem, chunk=2, progress=False)
    f = info.value
    assert (f.what.split(" [")[0], f.done, f.total) == (what, 4, 7)
    assert f.what.endswith(f"[{type(e).__name__}: {str(e).strip().splitlines()[0][:120]}]")
    assert str(f) == f"the distributed sweep stopped: {f.what}; 4 of 7 runs had finished"
    part = f.partial
    assert part.metrics["x_N"][:4].tobytes() == ref.metrics["x_N"][:4].tobytes()
    assert np.isnan(part.metrics["x_N"][4:]).all()
    assert part.failures == {j: f"not run ({f.what})" for j in (4, 5, 6)}
    assert rem.cancelled == [(4, True)]


def test_a_chunks_own_error_and_an_interrupt_propagate_unchanged(remote):
    prob = problem(N=2)
    for e in (ValueError("post failed"), KeyboardInterrupt()):
        rem = remote(fail={1: e})
        with pytest.raises(type(e)) as info:
            sw.sweep(prob, 6, client=rem, chunk=2, progress=False)
        assert info.value is e and rem.cancelled == [(3, True)]


def test_scatter_failures(remote):
    """A connection lost during the scatter is one failure, 0 of 7 done, nothing submitted;
    any other error is the caller's, unchanged."""
    plan, total = sw.make_plan(problem(), 7, 0)
    chunks = [(0, 4), (4, 3)]
    rem = remote(scatter_error=OSError("gone"), status="closed")
    with pytest.raises(sw.DistributedFailure) as info:
        sw._gather_dask(rem, "art", plan, chunks, lambda r: None)
    assert (info.value.what, info.value.done, info.value.total) == (
        "the connection to the Dask scheduler was lost", 0, 7)
    assert rem.submitted == [] and len(rem.scattered) == 1
    rem = remote(scatter_error=ValueError("not picklable"))
    with pytest.raises(ValueError, match="not picklable"):
        sw._gather_dask(rem, "art", plan, chunks, lambda r: None)


def gather(rem, clock, monkeypatch, n_chunks=1):
    monkeypatch.setattr(sw, "time", clock)
    monkeypatch.setattr(sw, "POLL_S", 0.25)
    monkeypatch.setattr(sw, "NO_WORKER_S", 2.0)
    chunks = [(2 * i, 2) for i in range(n_chunks)]
    got = []
    return got, lambda: sw._gather_dask(rem, None, None, [(s, c) for s, c in chunks],
                                        got.append)


def test_no_remote_left_stops_after_the_grace_time_asking_once_a_second(remote, monkeypatch):
    """Nothing finishes and nobody is left: polls every 0.25 s, asks the scheduler once a
    second (t = 1, 2, 3, 4), alone since t = 1, and stops when more than 2 s have passed
    (at t = 4; at t = 3 exactly 2 s have)."""
    clock = Clock()
    rem = remote(n=0, ready=lambda: False)
    rem.submit = lambda fn, *a, pure=True: Future(rem, lambda *x: chunk_result(0, 2), (), 0)
    _, run = gather(rem, clock, monkeypatch)
    with pytest.raises(sw.DistributedFailure) as info:
        run()
    assert info.value.what == "every Dask worker was lost (none joined within 2 s)"
    assert (info.value.done, info.value.total, clock.t) == (0, 2, 4.0)
    assert rem.asked == [0, 0, 0, 0] and rem.cancelled == [(1, True)]
    # one back at t = 2 restarts the grace time: alone from t = 3, stopped at t = 6
    clock = Clock()
    rem = remote(n=0, counts=[0, 1, 0, 0, 0, 0], ready=lambda: False)
    rem.submit = lambda fn, *a, pure=True: Future(rem, lambda *x: chunk_result(0, 2), (), 0)
    _, run = gather(rem, clock, monkeypatch)
    with pytest.raises(sw.DistributedFailure, match="none joined"):
        run()
    assert clock.t == 6.0 and rem.asked == [0, 1, 0, 0, 0, 0]


@pytest.mark.parametrize("status", ["running", "connecting"])
def test_a_busy_remote_is_asked_again_and_the_runs_finish(remote, monkeypatch, status):
    """nthreads() fails at t = 1 and 2 (a busy scheduler; the client running or reconnecting):
    the loop asks again later, and the chunks that finish from t = 2.5 are all collected."""
    clock = Clock()
    rem = remote(n=2, status=status, ready=lambda: clock.t >= 2.5,
                 nthreads_error=lambda i: TimeoutError("busy") if i < 2 else None)
    rem.submit = lambda fn, *a, pure=True: Future(rem, chunk_result, a[2:], 0)
    got, run = gather(rem, clock, monkeypatch, n_chunks=3)
    run()
    assert [g[0] for g in got] == [0, 2, 4] and clock.t == 2.5 and len(rem.asked) == 2


def test_a_remote_that_stops_answering_while_closed_is_lost(remote, monkeypatch):
    """One chunk done at t = 0, then nothing; at t = 1 nthreads() fails and the client is
    closed: one failure, 2 of 6 runs done."""
    clock = Clock()
    rem = remote(n=2, status="closed", ready=lambda once=iter([True]): next(once, False),
                 nthreads_error=lambda i: OSError("closed"))
    rem.submit = lambda fn, *a, pure=True: Future(rem, chunk_result, a[2:], 0)
    got, run = gather(rem, clock, monkeypatch, n_chunks=3)
    with pytest.raises(sw.DistributedFailure) as info:
        run()
    assert info.value.what == "the connection to the Dask scheduler was lost"
    assert (info.value.done, info.value.total, clock.t, len(got)) == (2, 6, 1.0, 1)


def test_lost_names_what_a_remote_error_says_was_lost():
    """_lost: the client's status or the message first, then the exception's class; a genuine
    chunk error is None."""
    pytest.importorskip("distributed")
    from distributed import CancelledError

    ok = types.SimpleNamespace(status="running", nthreads=lambda: {"a": 1, "b": 1, "c": 1})
    assert sw._lost(ok, ValueError("x")) is None
    assert sw._lost(ok, CancelledError("x")) == "Dask worker(s) were lost (3 worker(s) left)"
    for e in (KeyError("k"), TimeoutError("t"), OSError("o")):
        assert sw._lost(ok, e) == "Dask worker(s) were lost (3 worker(s) left)"
    lost = "the connection to the Dask scheduler was lost"
    assert sw._lost(ok, ValueError("scheduler-connection-lost")) == lost
    assert sw._lost(types.SimpleNamespace(status="closed"), ValueError("x")) == lost
    assert sw._lost(object(), ValueError("x")) is None     # no status: taken as running

    def gone():
        raise OSError("gone")
    assert sw._lost(types.SimpleNamespace(status="running", nthreads=gone),
                    CancelledError("x")) == lost


class FakeClient:
    """distributed.Client(address or cluster, timeout=...) as connect() calls it."""

    made = []

    def __init__(self, where, timeout=None):
        self.where, self.timeout, self.closed, self.waited = where, timeout, "open", None
        if where == "tcp://bad:1":
            raise ValueError("bad address")
        if where == "tcp://down:1":
            raise OSError("refused")
        if where == "tcp://slow:1":
            raise TimeoutError("slow")
        FakeClient.made.append(self)
        self.remote = Remote(n=3)

    def wait_for_workers(self, n, timeout=None):
        self.waited = (n, timeout)
        if self.where == "tcp://empty:1":
            raise TimeoutError("none")

    def scheduler_info(self, n_workers=-1):
        return self.remote.scheduler_info(n_workers)

    def close(self, timeout=None):
        self.closed = timeout
        if self.where == "tcp://noisy:1":
            raise RuntimeError("closing failed")


class FakeCluster:
    made = []

    def __init__(self, **kw):
        self.kw, self.closed = kw, None
        if isinstance(kw.get("n_workers"), int) and kw["n_workers"] == 7:
            raise FakeCluster.error
        FakeCluster.made.append(self)

    def close(self, timeout=None):
        self.closed = timeout


@pytest.fixture
def fake_dask(monkeypatch):
    distributed = pytest.importorskip("distributed")
    monkeypatch.setattr(distributed, "Client", FakeClient)
    monkeypatch.setattr(distributed, "LocalCluster", FakeCluster)
    FakeClient.made, FakeCluster.made = [], []
    return distributed


def test_connect_by_address_and_its_refusals(fake_dask):
    levels = {n: logging.getLogger(n).level for n in sw._DASK_LOGGERS}
    logging.getLogger("distributed.worker").setLevel(logging.INFO)
    try:
        with sw.connect(scheduler="tcp://ok:1", timeout=2.5) as (client, backend, n):
            assert (backend, n) == ("dask", 3)
            assert (client.where, client.timeout, client.waited) == ("tcp://ok:1", 2.5, (1, 2.5))
            assert all(logging.getLogger(k).level == logging.CRITICAL for k in sw._DASK_LOGGERS)
        assert client.closed == 2.5
        assert logging.getLogger("distributed.worker").level == logging.INFO
        assert logging.getLogger("tornado").level == levels["tornado"]
    finally:
        for k, v in levels.items():
            logging.getLogger(k).setLevel(v)
    with pytest.raises(ParameterError, match=r"parameter 'scheduler': must be a Dask scheduler "
                                             r"address such as tcp://host:8786"):
        with sw.connect(scheduler="tcp://bad:1"):
            pass
    with pytest.raises(sw.GncError, match=r"^scheduler 'tcp://down:1': not reachable within "
                                          r"5 s \(OSError\)$"):
        with sw.connect(scheduler="tcp://down:1"):
            pass
    with pytest.raises(sw.GncError, match=r"^scheduler 'tcp://slow:1': not reachable within "
                                          r"5 s \(TimeoutError\)$"):
        with sw.connect(scheduler="tcp://slow:1"):
            pass
    with pytest.raises(sw.GncError, match=r"^scheduler 'tcp://empty:1': no worker joined "
                                          r"within 1.5 s$"):
        with sw.connect(scheduler="tcp://empty:1", timeout=1.5):
            pass
    assert FakeClient.made[-1].where == "tcp://empty:1"
    assert FakeClient.made[-1].closed is None              # closed (no timeout) before refusing


def test_connect_starts_and_closes_a_local_pool(fake_dask):
    with sw.connect(workers=2, timeout=4.0) as (client, backend, n):
        assert (backend, n) == ("dask-local", 2)
        cl = FakeCluster.made[-1]
        assert cl.kw == {"n_workers": 2, "threads_per_worker": 1, "processes": True,
                         "dashboard_address": None, "silence_logs": logging.CRITICAL}
        assert client.where is cl
    assert (client.closed, cl.closed) == (4.0, 4.0)
    with sw.connect(workers=1) as (client, backend, n):        # one process is a pool
        assert (backend, n, FakeCluster.made[-1].kw["n_workers"]) == ("dask-local", 1, 1)
    # an error inside the block propagates; a close that fails does not replace it
    with pytest.raises(KeyError, match="inside"):
        with sw.connect(scheduler="tcp://noisy:1"):
            raise KeyError("inside")
    assert FakeClient.made[-1].closed == 5.0


@pytest.mark.parametrize("error", [OSError("no ports"), RuntimeError("no ports"),
                                   TimeoutError("no ports")])
def test_a_local_pool_that_cannot_start_is_one_line(fake_dask, error):
    FakeCluster.error = error
    with pytest.raises(sw.GncError, match=r"^could not start a Dask LocalCluster of 7 worker "
                                          r"processes: no ports$"):
        with sw.connect(workers=7):
            pass


def test_address_schemes_and_a_missing_distributed(monkeypatch):
    pytest.importorskip("distributed")
    import importlib.util
    import sys

    s = sw.supported_schemes()
    assert s["tcp"] is None and "TLS certificates" in s["tls"] and "in-process" in s["inproc"]
    assert s["ws"] == s["wss"] == "is not supported by gnc-sym; use tcp://"
    has_ucx = bool(importlib.util.find_spec("ucp") or importlib.util.find_spec("distributed_ucxx"))
    assert (s["ucx"] is None) == has_ucx
    sw.connect(scheduler="TCP://h:1")                       # scheme case-insensitive
    sw.connect(scheduler="h:8786")                          # no scheme: tcp
    usable = "tcp://" + (", ucx://" if has_ucx else "")
    with pytest.raises(ParameterError, match=rf"parameter 'scheduler': unknown address scheme "
                                             rf"'nope://' \(usable here: {usable}\)"):
        sw.connect(scheduler="nope://x")
    with pytest.raises(ParameterError, match=r"parameter 'scheduler': 'tls://' needs TLS"):
        sw.connect(scheduler="tls://h:1")
    with pytest.raises(ParameterError, match=r"'ws://' is not supported"):
        sw.connect(scheduler="ws://h:1")
    monkeypatch.setitem(sys.modules, "distributed", None)
    for kw, flag in (({"workers": 2}, "--workers"), ({"scheduler": "tcp://h:1"}, "--scheduler")):
        with pytest.raises(sw.GncError, match=rf"^{flag} needs Dask distributed, which is not "
                                              r"installed: pip install 'gnc_sym\[distributed\]'$"):
            sw.connect(**kw)


# ------------------------------------------------------------------------------ the record
class Ticks:
    """time as sweep.py reads it, every clock moving by a fixed tick per reading."""

    def __init__(self, wall=1.0, cpu=0.5):
        self.w, self.c, self.dw, self.dc = 1000.0, 50.0, wall, cpu

    def perf_counter(self):
        self.w += self.dw
        return self.w

    def process_time(self):
        self.c += self.dc
        return self.c


def test_compile_and_task_times_by_a_ticking_clock(monkeypatch):
    """Every clock reading advances 1 s (wall) or 0.5 s (CPU): nothing reads the wall clock
    between the two readings around the build, so compile_s is one tick; each of the three
    chunks reads each clock twice, so task_s = 3 x 1 s and task_cpu_s = 3 x 0.5 s."""
    prob = problem(N=2)
    sw.sweep(prob, 5, chunk=2, progress=False)           # built and loaded once before
    monkeypatch.setattr(sw, "time", Ticks())
    r = sw.sweep(prob, 5, chunk=2, progress=False)
    assert (r.compile_s, r.task_s, r.task_cpu_s) == (1.0, 3.0, 1.5)
    assert 3.0 <= r.wall_time_s <= 10.0     # the chunks' six readings and the end: 7 ticks


def test_a_run_whose_evaluation_failed_is_named_at_its_own_index(monkeypatch):
    """The driver's return code of run 1 of the chunk starting at 2 (and of run 0 of the
    first) is that run's failure; the other runs are untouched."""
    real = sw.run_chunk

    def flag(art, plan, s, c):
        out = list(real(art, plan, s, c))
        if c == 2 and s in (0, 2):
            out[3] = np.array([3, 0] if s == 0 else [0, 4], dtype=np.intc)
        return tuple(out)
    monkeypatch.setattr(sw, "run_chunk", flag)
    r = sw.sweep(problem(N=2), 5, chunk=2, progress=False)
    assert r.failures == {0: "evaluation failed (code 3)", 3: "evaluation failed (code 4)"}
    assert r.ok.tolist() == [False, True, True, False, True]


def test_calibration_doubles_its_steps_until_the_cpu_time_is_measurable(monkeypatch):
    """A run costs 2**-20 s of CPU per step (a stand-in chunk moving a fake CPU clock):
    2000, 4000, 8000, 16000 steps take less than 0.02 s, 32000 steps 0.0305 s, so the
    calibration flies those five, one run each from run 0, on one thread, with no draws and
    no post; t_run = N x 2**-20. A run of 3000 steps is flown whole once (2000, then 3000)."""
    cpu = types.SimpleNamespace(t=1234.5)
    flown = []

    def chunk(art, plan, start, count):
        flown.append((plan.N, start, count, plan.threads, plan.vary, plan.grid, plan.reps,
                      plan.post))
        cpu.t += plan.N * 2.0 ** -20
    monkeypatch.setattr(sw, "run_chunk", chunk)
    monkeypatch.setattr(sw, "time", types.SimpleNamespace(process_time=lambda: cpu.t))
    prob = problem(N=10 ** 6, post=lambda f, p: {"y": f["x"]}, post_names=["y"])
    plan, _ = sw.make_plan(prob, 8, 1, vary={"k": sw.Uniform(0.4, 0.6)},
                           grid={"c": [1.0, 2.0]}, threads=3)
    t = sw.calibrate_run_s(prob, plan, art="artefact")
    assert t == 10 ** 6 * 2.0 ** -20
    assert [f[0] for f in flown] == [2000, 4000, 8000, 16000, 32000]
    assert {f[1:] for f in flown} == {(0, 1, 1, (), (), 1, None)}
    flown.clear()
    plan, _ = sw.make_plan(problem(N=3000), 8, 1)
    assert sw.calibrate_run_s(problem(N=3000), plan, art="artefact") == 3000 * 2.0 ** -20
    assert [f[0] for f in flown] == [2000, 3000]
    flown.clear()
    plan, _ = sw.make_plan(problem(N=5), 8, 1)              # shorter than the first run
    assert sw.calibrate_run_s(problem(N=5), plan, art="artefact") == 5 * 2.0 ** -20
    assert [f[0] for f in flown] == [5]
    # a first run of exactly CALIBRATION_MIN_CPU_S is enough (>=): no second run
    monkeypatch.setattr(sw, "run_chunk", lambda *a: flown.append(a[1].N) or setattr(
        cpu, "t", 0.02))
    cpu.t = 0.0
    flown.clear()
    plan, _ = sw.make_plan(problem(N=10 ** 6), 8, 1)
    assert sw.calibrate_run_s(problem(N=10 ** 6), plan, art="a") == 0.02 / 2000 * 10 ** 6
    assert flown == [2000]
    plan, _ = sw.make_plan(problem(N=5), 8, 1)
    # a run too fast for the clock counts 1e-9 s, not 0
    monkeypatch.setattr(sw, "run_chunk", lambda *a: flown.append(a[1].N))
    flown.clear()
    assert sw.calibrate_run_s(problem(N=5), plan, art="artefact") == 1e-9 / 5 * 5
    # without an artefact the VM chunk is timed instead
    vm = []
    flown.clear()
    monkeypatch.setattr(sw, "_run_chunk_vm", lambda problem, plan, s, c: vm.append(
        (plan.N, s, c)) or setattr(cpu, "t", cpu.t + 1.0))
    assert sw.calibrate_run_s(problem(N=5), plan) == 1.0 and vm == [(5, 0, 1)] and flown == []


def test_check_size_counts_at_least_one_in_parallel():
    """workers 0, None or negative count as one: the message says 1 worker(s)."""
    p = problem(N=100)
    plan, total = sw.make_plan(p, 10, 0)
    import os as _os
    old = _os.environ.get("GNC_SYM_MEMORY")
    _os.environ["GNC_SYM_MEMORY"] = "10"
    try:
        for w in (0, None, -3):
            with pytest.raises(ParameterError, match=r"\(\d+ stored values per run, 1 worker\(s\)"):
                sw.check_size(p, plan, total, w, run_s=0.01)
    finally:
        if old is None:
            del _os.environ["GNC_SYM_MEMORY"]
        else:
            _os.environ["GNC_SYM_MEMORY"] = old
    for w in (0, None, -3):
        assert sw.check_size(p, plan, 10, w, run_s=0.01) == pytest.approx(0.3, rel=1e-12)
    assert sw.check_size(p, plan, 0, 2, run_s=0.01) == 0.0          # no run: nothing to divide


def test_a_result_built_by_hand_records_no_run():
    """SweepResult's record defaults: local, 1 worker, chunks of 1, no times, no digest."""
    r = sw.SweepResult(name="n", runs=0, seed=0, params={}, metrics={}, failures={},
                       worst_metric="m")
    assert (r.backend, r.workers, r.chunk, r.wall_time_s, r.compile_s, r.digest, r.task_s,
            r.task_cpu_s) == ("local", 1, 1, 0.0, 0.0, "", 0.0, 0.0)


# ------------------------------------------------------------------------------ artefacts and the VM
def test_c_names_of_any_label():
    """Labels become C identifiers: every non-alphanumeric character an underscore, an s_
    prefix where the result would not start with a letter."""
    p = problem(name="3-dof ship")
    assert p.metrics.name() == "s_3_dof_ship_metrics"
    assert sw.build_artefact(p).cname == "sweep_3_dof_ship"
    assert problem(name="lag p").metrics.name() == "lag_p_metrics"


def test_artefacts_are_cached_per_problem_and_the_oldest_of_nine_dropped():
    """build_artefact returns the same object for the same problem; with post the final state
    is stored after the metrics (n_m 2 + 1); a ninth problem drops the first one's entry."""
    base = [problem(name=f"cache{i}") for i in range(9)]
    first = sw.build_artefact(base[0])
    assert sw.build_artefact(base[0]) is first and first.n_m == 2 and first.nx == 1
    assert first.n_p == 2
    post = problem(name="cache0", post=lambda f, p: {"y": f["x"]}, post_names=["y"])
    assert sw.build_artefact(post).n_m == 3
    for q in base[1:8]:
        sw.build_artefact(q)
    # base[0], post and base[1..7] make 9 entries of 8: base[0]'s went first
    kept = sw.build_artefact(base[7])
    assert sw.build_artefact(base[7]) is kept
    again = sw.build_artefact(base[0])
    assert again is not first and again.digest == first.digest


def test_vm_sweep_with_accumulators_post_and_refused_draws(monkeypatch):
    """No compiler, no compiled metrics: post's metrics from the stored final states (a step
    count accumulated, the gap to c), k ~ N(0.3, 0.5) on a positive k (refused runs NaN),
    chunks of 3: each run that flew is the RK4 closed form, its count N."""
    monkeypatch.setattr(sw.codegen, "find_compiler", lambda *a, **k: None)
    p = problem(N=4, metrics=None, accumulate={"n": ("sum", lambda x, xn, p: 1.0)},
                post=lambda f, q: {"gap": f["x"] - q["c"], "n": f["n"]}, post_names=["gap", "n"])
    assert p.metric_names == ["gap", "n"]       # no compiled metrics: post's only
    with pytest.warns(Warning, match="no C compiler"):
        r = sw.sweep(p, 8, 1, vary={"k": sw.Normal(0.3, 0.5)}, chunk=3, progress=False)
    k = r.params["k"]
    assert sorted(r.failures) == np.flatnonzero(k <= 0).tolist() == [0, 3, 4]
    for j in range(8):
        if k[j] <= 0:
            assert all(np.isnan(r.metrics[n][j]) for n in ("n", "gap"))
            continue
        z = -k[j] * 0.1
        x4 = 1.0 + (1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24) ** 4
        assert r.metrics["gap"][j] == pytest.approx(x4 - 1.0, rel=1e-12)
        assert r.metrics["n"][j] == 4.0


# ------------------------------------------------------------------------------ the result's parts
def test_the_worst_metric_is_chosen_by_name_or_refused():
    p = problem(N=3, worst="twice")
    r = sw.sweep(p, 3, 0, vary={"k": sw.Uniform(0.4, 0.6)}, progress=False)
    assert r.worst_metric == "twice" and r.worst()["value"] == r.metrics["twice"].max()
    assert sw.sweep(problem(N=3), 2, 0, progress=False).worst_metric == "x_N"   # the first
    with pytest.raises(ParameterError, match=r"^parameter 'worst': must be a metric "
                                             r"\(x_N, twice\)"):
        sw.sweep(problem(N=3, worst="x"), 2, 0, progress=False)


def test_failures_are_listed_by_run_and_name_every_non_finite_metric():
    """k ~ N(0.5, 1) refuses some runs (found while drawing), c ~ N(3, 2) makes log and sqrt
    of x_N - 2 non-finite for others (found after the runs): one dict in run order, both
    metrics named."""
    p = problem(N=5, metrics=lambda x, q: {"log": ca.log(x["x"] - 2.0),
                                           "root": ca.sqrt(x["x"] - 2.0)})
    r = sw.sweep(p, 30, 4, vary={"k": sw.Normal(0.5, 1.0), "c": sw.Normal(2.0, 2.0)},
                 progress=False)
    k, c = r.params["k"], r.params["c"]
    z = -k * 0.1
    x5 = c + (2.0 - c) * (1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24) ** 5
    drawn = {j for j in range(30) if k[j] <= 0}
    below = {j for j in range(30) if j not in drawn and x5[j] < 2.0}
    assert drawn and below and list(r.failures) == sorted(drawn | below)
    assert all(r.failures[j] == "non-finite metric(s): log, root" for j in below)


def test_csv_of_a_sweep_with_nothing_varied(tmp_path):
    r = sw.sweep(problem(N=2), 2, 0, progress=False)
    assert r.params == {}
    rows = r.to_csv(tmp_path / "n.csv").read_text().splitlines()
    assert rows[0] == "run,x_N,twice,failure" and len(rows) == 3 and rows[2].startswith("1,")


def test_a_scatter_that_times_out_says_so(remote):
    """A scatter that does not finish within SCATTER_TIMEOUT_S while the client is connected
    is one failure naming the timeout, 0 of 7 done, nothing submitted (it was reported as lost
    workers: TimeoutError is an OSError); closed meanwhile, it is the lost connection."""
    plan, total = sw.make_plan(problem(), 7, 0)
    rem = remote(scatter_error=TimeoutError("slow"))
    with pytest.raises(sw.DistributedFailure) as info:
        sw._gather_dask(rem, "art", plan, [(0, 4), (4, 3)], lambda r: None)
    assert (info.value.what, info.value.done, info.value.total) == (
        "the compiled loop could not be sent to every worker within 120 s", 0, 7)
    assert rem.submitted == []
    rem = remote(scatter_error=TimeoutError("slow"), status="closing")
    with pytest.raises(sw.DistributedFailure) as info:
        sw._gather_dask(rem, "art", plan, [(0, 7)], lambda r: None)
    assert info.value.what == "the connection to the Dask scheduler was lost"


def accumulating(name, **kw):
    """x' = -k (x - c) with n counting the steps: states x, n."""
    return problem(name=name, accumulate={"n": ("sum", lambda x, xn, p: 1.0)}, **kw)


def test_post_reads_each_stored_state_after_the_compiled_metrics():
    """One compiled metric (3x), then the stored final states x and n: post sees x and n by
    name (x_N in closed form, n = N), a scalar it returns is broadcast to every run, a name it
    does not return is refused, and with no post names only the compiled metrics remain."""
    seen = {}

    def post(f, q):
        seen.update(f)
        return {"gap": f["x"] - q["c"], "steps": f["n"], "one": 1.0}
    p = accumulating("postn", N=6, metrics=lambda x, q: {"thrice": 3 * x["x"]}, post=post,
                     post_names=["gap", "steps", "one"])
    r = sw.sweep(p, 4, 2, vary={"k": sw.Uniform(0.4, 0.6)}, progress=False)
    z = -r.params["k"] * 0.1
    x6 = 1.0 + (1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24) ** 6
    np.testing.assert_allclose(r.metrics["thrice"], 3 * x6, rtol=1e-13)
    np.testing.assert_allclose(r.metrics["gap"], x6 - 1.0, rtol=1e-12)
    assert r.metrics["steps"].tolist() == [6.0] * 4 and r.metrics["one"].tolist() == [1.0] * 4
    assert set(seen) == {"x", "n"}
    bad = accumulating("postbad", N=2, post=lambda f, q: {"gap": f["x"]}, post_names=["gap", "y"])
    with pytest.raises(sw.GncError, match="^post returned no metric y$"):
        sw.sweep(bad, 2, 0, progress=False)
    none = accumulating("postnone", N=2, post=lambda f, q: {}, post_names=[])
    assert list(sw.sweep(none, 2, 0, progress=False).metrics) == ["x_N", "twice"]


def test_with_accumulators_of_an_mx_signal():
    """An MX signal makes the accumulated step MX; the numbers are those of the SX case."""
    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    step = ca.Function("s", [x, p], [p * x])
    xm, xnm, pm = ca.MX.sym("x"), ca.MX.sym("xn"), ca.MX.sym("p")
    sig = ca.Function("g", [xm, xnm, pm], [ca.vertcat(ca.fabs(xnm - xm), xnm)])
    acc = sw.with_accumulators(step, sig, ["max", "sum"])
    assert acc.is_a("MXFunction")
    z = ca.DM([1.0, 0.0, 0.0])
    for _ in range(3):
        z = acc(z, -2.0)
    assert np.array(z).ravel().tolist() == [-8.0, 12.0, -6.0]


def test_held_values_are_checked_against_the_domain():
    p = problem()
    with pytest.raises(ParameterError, match="^parameter 'k': must be > 0"):
        sw.make_plan(p, 2, 0, vary={"k": -1.0})
    with pytest.raises(ParameterError, match="parameter 'k': must be a Uniform or Normal"):
        sw.make_plan(p, 2, 0, vary={"k": True})
    plan, _ = sw.make_plan(p, 2, 0, vary={"k": np.float64(2.5), "c": 3})
    assert plan.nominal.tolist() == [2.5, 3.0] and plan.vary == ()
    # an entry removed (None) or held does not end the others' processing
    plan, _ = sw.make_plan(p, 2, 0, vary={"k": None, "c": 4.0})
    assert plan.nominal.tolist() == [0.5, 4.0] and plan.vary == ()
    plan, _ = sw.make_plan(p, 2, 0, vary={"k": 2.0, "c": sw.Uniform(0.0, 1.0)})
    assert plan.nominal.tolist() == [2.0, 1.0] and plan.vary == ((1, sw.Uniform(0.0, 1.0)),)


def test_check_size_messages_name_the_grid_and_the_kind_of_estimate(monkeypatch):
    p = problem(N=100)
    plan, total = sw.make_plan(p, 10, 0, grid={"c": [1.0, 2.0]})
    assert total == 20
    monkeypatch.setenv("GNC_SYM_TIME_LIMIT", "1e-12")
    with pytest.raises(ParameterError, match=r"^parameter 'runs, grid, steps': 20 runs x 100 "
                                             r"steps \(4 stored values per run, 2 worker\(s\), "
                                             r"static estimate [0-9.e+-]+ s per run\) would"):
        sw.check_size(p, plan, total, 2)
    with pytest.raises(ParameterError, match=r"measured 0\.01 s per run x safety 3\) would "
                                             r"take"):
        sw.check_size(p, plan, total, 2, run_s=0.01)
    assert sw.check_size(p, plan, total, 2, run_s=0.01, force_large=True) > 0
    monkeypatch.setenv("GNC_SYM_MEMORY", "10")
    with pytest.raises(ParameterError, match=r"^parameter 'runs, grid': 20 runs"):
        sw.check_size(p, plan, total, 2, force_large=True)


def test_ucx_is_usable_with_either_package(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    for have in ("ucp", "distributed_ucxx"):
        monkeypatch.setattr(importlib.util, "find_spec",
                            lambda n, *a, _h=have: object() if n == _h else real(n, *a))
        assert sw.supported_schemes()["ucx"] is None
    monkeypatch.setattr(importlib.util, "find_spec", lambda n, *a: None)
    assert sw.supported_schemes()["ucx"] == "needs ucx-py (UCX), which is not installed"


def test_a_remote_sweep_calibrates_on_what_flies_it(remote, monkeypatch):
    """With a compiler here the calibration flies the loaded artefact; without one (workers
    compile) the artefact is still built and sent, the calibration runs in the VM."""
    seen = []

    class Stop(Exception):
        pass

    def cal(problem, plan, art=None):
        seen.append(art)
        raise Stop
    monkeypatch.setattr(sw, "calibrate_run_s", cal)
    p = problem(N=3)
    with pytest.raises(Stop):
        sw.sweep(p, 4, client=remote(), progress=False)
    assert isinstance(seen[-1], sw.Artefact)
    monkeypatch.setattr(sw.codegen, "find_compiler", lambda *a, **k: None)
    monkeypatch.setattr(sw.Artefact, "load", lambda self: pytest.fail("loaded here"))
    with pytest.raises(Stop):
        sw.sweep(p, 4, client=remote(), progress=False)
    assert seen[-1] is None


def test_draws_that_overflow_are_refused_not_flown():
    """A range or a standard deviation beyond the largest double overflows to ±inf: such runs
    are refused with the reason, on a real parameter too (check_value's finite rule). The
    expected runs from numpy's Philox stream: u > 0 for Uniform(-1e308, 1e308) (hi - lo = inf),
    |1e308 z| = inf for Normal(0, 1e308)."""
    p = problem()
    plan, total = sw.make_plan(p, 40, 7, vary={"c": sw.Normal(0.0, 1e308)})
    P, bad = sw.draw(plan, 0, total)
    z = np.array([np.random.Generator(np.random.Philox(
        key=np.array([j, 7], dtype=np.uint64))).standard_normal() for j in range(40)])
    with np.errstate(over="ignore"):
        over = set(np.flatnonzero(np.isinf(1e308 * z)).tolist())
    assert over and set(bad) == over
    j = min(over)
    assert bad[j] == f"parameter 'c' drawn {P[j, 1]:.6g}, outside its domain (real)"
    assert P[j, 1] in (np.inf, -np.inf)
    plan, total = sw.make_plan(p, 5, 0, vary={"c": sw.Uniform(-1e308, 1e308)})
    P, bad = sw.draw(plan, 0, total)
    assert set(bad) == set(range(5)) and bad[0].startswith("parameter 'c' drawn inf")
    r = sw.sweep(p, 5, 0, vary={"c": sw.Uniform(-1e308, 1e308)}, progress=False)
    assert all(r.failures[j].startswith("parameter 'c' drawn inf") for j in range(5))


def test_vm_chunk_times_by_a_ticking_clock(monkeypatch):
    """The VM chunks time themselves as the compiled ones: one tick of each clock per chunk."""
    monkeypatch.setattr(sw.codegen, "find_compiler", lambda *a, **k: None)
    monkeypatch.setattr(sw, "time", Ticks())
    with pytest.warns(Warning, match="no C compiler"):
        r = sw.sweep(problem(N=2), 5, chunk=2, progress=False)
    assert (r.compile_s, r.task_s, r.task_cpu_s) == (1.0, 3.0, 1.5)


def test_a_local_sweep_records_a_count_of_one_and_its_default_chunk():
    """Locally: 1 worker, and the default chunk for 10 runs is min(ceil(1 s / run cost),
    ceil(10 / 4), 1000) = 3 (the run cost of this loop is far below a second)."""
    p = problem(N=2)
    assert sw.run_cost_s(p) < 0.1
    r = sw.sweep(p, 10, progress=False)
    assert (r.workers, r.chunk, r.backend) == (1, 3, "local")


def test_an_artefact_is_refused_whatever_side_of_its_digest_the_corruption_hashes():
    """The digest check is an equality: corruptions hashing above and below the true digest
    are both refused before anything is compiled."""
    import hashlib

    art = sw.build_artefact(problem(name="digest"))
    sides = {}
    for i in range(64):
        src = art.source + f"\n/* {i} */\n".encode()
        sides.setdefault(hashlib.sha256(src).hexdigest() > art.digest, src)
        if len(sides) == 2:
            break
    assert set(sides) == {True, False}
    for src in sides.values():
        bad = sw.Artefact(art.cname, src, art.digest, art.nx, art.n_p, art.n_m)
        with pytest.raises(sw.GncError, match="does not match its digest"):
            bad.load()
