"""Monte Carlo and parameter sweeps of a compiled closed loop: one call, locally or on Dask.

A sweep runs ``M`` independent closed-loop simulations of ``N`` steps

.. math::
    x^{(j)}_N = \\mathrm{step}^{\\circ N}\\big(x_0;\\ p^{(j)}\\big), \\qquad
    m^{(j)} = \\mathrm{metrics}\\big(x^{(j)}_N,\\ p^{(j)}\\big), \\qquad j = 0, \\dots, M-1

where ``step`` is a named :class:`gnc_sym.simulate.Step` (``Model.step(h)`` of a loop composed
by name), every value (start, parameters, metrics) is given **by name** (:class:`SweepProblem`
maps names to positions once and refuses unknown and missing ones), and the runs differ only in
the parameters drawn by name:

- at random, :class:`Uniform` ``(lo, hi)`` or :class:`Normal` ``(mean, std)``, from a seed;
- on a grid (values by name; every combination, ``runs`` draws of the random ones at each point).

Metrics are computed in the compiled code (a CasADi Function of the final state and ``p``, with
running maxima and sums over the run kept by :func:`with_accumulators`), or from the stored final
states in numpy after each chunk (``SweepProblem.post``), where the chunk ran.

**Same answer everywhere.** Run ``j`` draws its parameters from its own Philox counter-based
generator keyed by ``(j, seed)`` (Salmon et al., "Parallel random numbers: as easy as 1, 2, 3",
SC'11; ``numpy.random.Philox``), never from the order of execution: the parameters, and the
metrics computed from them, are bitwise the same whatever the chunking, local or distributed.

**Compiled once, by digest.** The loop's step and its metrics are generated as C together with a
small OpenMP driver that runs a chunk of any size for any horizon N (N steps of the step, then
the metrics; ``#pragma omp parallel for`` over the runs, each thread with its own CasADi work
arrays and state buffers), so one artefact serves every N and chunk size; the
C text and its SHA-256 digest form an :class:`Artefact`. Locally the chunks run one after the
other in this process, each an OpenMP map over the cores (the parallelism of
:func:`gnc_sym.simulate.monte_carlo`). With a Dask client the artefact is scattered to every
worker (once per sweep), each worker verifies the digest, compiles the text once into
its own cache (:func:`gnc_sym.codegen.compile_source`) and runs one chunk per task; no CasADi
Function is pickled. Dask reruns the chunks of a worker that dies.

References
----------
CasADi user guide, "map, mapaccum and fold" and "Generating C code"; Dask distributed,
"Futures" (``Client.scatter``, ``Client.submit``, ``as_completed``); J. K. Salmon, M. A. Moraes,
R. O. Dror, D. E. Shaw, SC'11 (Philox).
"""
from __future__ import annotations

import csv
import ctypes
import dataclasses
import hashlib
import math
import os
import tempfile
import threading
import time
import warnings
from pathlib import Path

import casadi as ca
import numpy as np

from gnc_sym import codegen, simulate
from gnc_sym.errors import GncError, ParameterError
from gnc_sym.io import refuse_existing_file
from gnc_sym.model import check_value

__all__ = ["Uniform", "Normal", "SweepProblem", "SweepResult", "Artefact", "build_artefact",
           "parse_range", "check_range", "draw", "run_chunk", "with_accumulators", "connect",
           "default_chunk", "run_cost_s", "calibrate_run_s", "check_size", "make_plan", "sweep",
           "DISTRIBUTED_EXTRA"]

#: The pyproject extra that brings Dask distributed.
DISTRIBUTED_EXTRA = "distributed"
#: Flags of the sweep's C, those of every compiled run (:data:`gnc_sym.codegen.DEFAULT_FLAGS`):
#: among them no fused multiply-add contraction (gcc contracts by default where the CPU has FMA,
#: e.g. aarch64 or -march=native), so that workers of different CPUs give the same bits. (The
#: same compiler and libm on every worker are still assumed: sin, atan2, ... may differ in the
#: last bit between C libraries.)
COMPILE_FLAGS = codegen.DEFAULT_FLAGS
#: Most runs per chunk by default (a UAV chunk of 1000 runs of 1500 steps is ~1 s of one core).
MAX_DEFAULT_CHUNK = 1000


# --------------------------------------------------------------------------------------------
# Distributions
# --------------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Uniform:
    """Uniform on [lo, hi]: ``lo + (hi - lo) * u`` with ``u`` uniform in [0, 1) (53-bit)."""

    lo: float
    hi: float
    kind = "uniform"

    def values(self, u):
        """Map standard draws ``u`` to values (IEEE multiply and add: the same on every CPU)."""
        return self.lo + (self.hi - self.lo) * u

    def describe(self):
        """The range as the CLI writes it, ``LO:HI``."""
        return f"{self.lo:g}:{self.hi:g}"


@dataclasses.dataclass(frozen=True)
class Normal:
    """Normal with ``mean`` and standard deviation ``std``: ``mean + std * z``, z ~ N(0, 1)."""

    mean: float
    std: float
    kind = "normal"

    def values(self, z):
        """Map standard normal draws ``z`` to values."""
        return self.mean + self.std * z

    def describe(self):
        """The distribution as text, ``N(mean, std)``."""
        return f"N({self.mean:g}, {self.std:g})"


def _finite(name, v):
    return check_value(name, v, "real")   # a finite number, or ParameterError naming it


def check_range(name, dist, domain="real"):
    """Refuse a distribution that is empty or leaves the parameter's domain.

    Uniform: ``lo <= hi``, both ends finite and inside ``domain`` (for ``nonzero`` the interval
    must not contain 0). Normal: ``std >= 0`` and a finite mean inside the domain (draws that land
    outside it are failed runs, with the reason). Returns ``dist`` with float fields.
    """
    if isinstance(dist, Uniform):
        lo, hi = _finite(name, dist.lo), _finite(name, dist.hi)
        if lo > hi:
            raise ParameterError(name, "range LO:HI needs LO <= HI", f"{lo:g}:{hi:g}")
        for end in (lo, hi):
            try:
                check_value(name, end, domain)
            except ParameterError:
                raise ParameterError(name, f"range must lie in the parameter's domain "
                                     f"({domain})", f"{lo:g}:{hi:g}") from None
        if domain == "nonzero" and lo < 0 < hi:
            raise ParameterError(name, "range must not contain 0 (domain nonzero)",
                                 f"{lo:g}:{hi:g}")
        return Uniform(lo, hi)
    if isinstance(dist, Normal):
        mean, std = _finite(name, dist.mean), _finite(name, dist.std)
        if std < 0:
            raise ParameterError(name, "normal standard deviation must be >= 0", std)
        check_value(name, mean, domain)
        return Normal(mean, std)
    raise ParameterError(name, "must be a Uniform or Normal distribution", dist)


def parse_range(name, text):
    """``"LO:HI"`` -> :class:`Uniform`; ``"VALUE"`` -> ``float`` (the parameter held there)."""
    text = str(text).strip()
    if ":" in text:
        lo, _, hi = text.partition(":")
        try:
            return Uniform(float(lo), float(hi))
        except ValueError:
            raise ParameterError(name, "must be LO:HI (two numbers) or one number",
                                 text) from None
    try:
        return float(text)
    except ValueError:
        raise ParameterError(name, "must be LO:HI (two numbers) or one number", text) from None


# --------------------------------------------------------------------------------------------
# Problem and compiled artefact
# --------------------------------------------------------------------------------------------

@dataclasses.dataclass
class SweepProblem:
    """A closed loop to sweep, every value by name: named step, start, horizon, parameters, metrics.

    Built from a named :class:`gnc_sym.simulate.Step` (``Model.step(h)`` of a loop without
    external inputs, e.g. one composed by :func:`gnc_sym.model.interconnect`), as
    :func:`gnc_sym.simulate.simulate` and :func:`gnc_sym.simulate.monte_carlo` take it. On
    construction the names are mapped to positions once, and every refusal (an unknown or missing
    name, a value outside its domain, a bare Function) is one line naming the argument, the name
    and the rule. After construction ``step`` is the compiled engine's ``(z, p) -> z_next``
    Function (``z`` = the states, then the accumulators), ``x0`` the start in that order,
    ``params`` every parameter in the order of ``p`` and ``metrics`` a ``(z_N, p)`` Function;
    the named step stays in ``named_step``.

    Attributes
    ----------
    name : str
        Label (scenario name), used in the C symbol names.
    step : gnc_sym.simulate.Step
        The loop's named step (no external inputs).
    x0 : dict of str to float
        Initial state by name: every state of the step (refused when one is missing or unknown);
        accumulators may be given too (default 0).
    N : int
        Steps per run.
    params : dict of str to float, optional
        Nominal values by name, overriding the model's defaults (a parameter without a default
        must be given; unknown names are refused; domains checked).
    domains : dict of str to str
        Domains stricter than the model's, by parameter name (``real``, ``positive``,
        ``nonnegative``, ``nonzero``); the model's domain otherwise.
    metrics : callable, optional
        ``metrics(x, p) -> {metric: expression}`` with ``x`` the final states (and accumulators)
        and ``p`` the parameters as dicts of CasADi symbols by name; each expression a scalar.
        Without it the metrics are the final states (named by ``state_names``).
    accumulate : dict of str to (how, signal), optional
        Running quantities over the run, kept in the compiled step (:func:`with_accumulators`):
        ``{name: ("max" | "sum", signal)}`` with ``signal(x, x_next, p) -> expression`` of the
        states before and after each step and the parameters, dicts of symbols by name.
    vary : dict of str to Uniform or Normal
        Default random variation by name (the CLI's ``--set`` replaces or adds entries).
    worst : str, optional
        The metric whose largest value marks the worst run (default: the first metric).
    units : dict of str to str
        Units of metrics (parameters' units come from the model), for the record.
    post : callable, optional
        Metrics computed from the stored final states after each chunk, in numpy (on the worker
        that ran it): ``post(final, params) -> {name: array}`` with ``final`` the final states
        by state name and ``params`` every parameter by name, arrays of one value per run of the
        chunk. To run on Dask it must be picklable: a function of a module the workers can
        import (cloudpickle sends a function of ``__main__`` by value).
    post_names : list of str
        Names of the metrics ``post`` returns (after the compiled ones).

    Raises
    ------
    ParameterError
        ``step`` not a named Step, unknown or missing names in ``x0``, ``params``, ``domains``,
        ``vary``, ``accumulate``, a value outside its domain, a metric that is not a scalar.

    Examples
    --------
    >>> from gnc_sym.model import Model
    >>> m = Model("decay"); x = m.state("x"); k = m.param("k", 0.5, domain="positive")
    >>> _ = m.set_dynamics(x=-k * x)
    >>> prob = SweepProblem("decay", m.step(0.1), {"x": 1.0}, 10, params={"k": 0.7},
    ...                     metrics=lambda x, p: {"x_N": x["x"]})
    >>> prob.params, prob.metric_names
    ({'k': 0.7}, ['x_N'])
    """

    name: str
    step: object
    x0: dict
    N: int
    params: dict | None = None
    domains: dict = dataclasses.field(default_factory=dict)
    metrics: object = None
    accumulate: dict | None = None
    vary: dict = dataclasses.field(default_factory=dict)
    worst: str | None = None
    units: dict = dataclasses.field(default_factory=dict)
    post: object = None
    post_names: list = dataclasses.field(default_factory=list)
    state_names: list = dataclasses.field(init=False, default=None)
    dt: float | None = dataclasses.field(init=False, default=None)
    named_step: object = dataclasses.field(init=False, default=None, repr=False)

    def __post_init__(self):
        from gnc_sym.model import _suggest
        from gnc_sym.simulate import Step

        who = f"SweepProblem '{self.name}'"
        if not isinstance(self.step, Step):
            raise ParameterError("step", f"{who}: must be a named Step (Model.step(h), e.g. of a "
                                 "loop composed by interconnect); a bare Function's states and "
                                 "parameters have no names", type(self.step).__name__)
        named = self.named_step = self.step
        m = named.model
        if m.inputs:
            raise ParameterError("step", f"{who}: the step has external inputs "
                                 f"{m.input_names}; a sweep needs a closed loop (connect them, or "
                                 "make them parameters)")
        if isinstance(self.N, bool) or not isinstance(self.N, (int, np.integer)) or self.N < 1:
            raise ParameterError("N", "must be an integer >= 1", self.N)
        self.N = int(self.N)
        # parameters by name: overrides of the defaults, domains checked
        params = self.params if self.params is not None else {}
        if not isinstance(params, dict):
            raise ParameterError("params", f"{who}: must be a dict by name (the parameters: "
                                 f"{', '.join(m.param_names)}), not a sequence", type(params).__name__)
        for k in params:
            if k not in m.param_names:
                raise ParameterError("params", f"{who}: '{k}' is not a parameter of "
                                     f"'{m.name}'{_suggest(k, m.param_names)}")
        for v in m.params:
            if v.name not in params and v.default is None:
                raise ParameterError("params", f"{who}: no value for parameter '{v.name}' (it "
                                     "has no default)")
        for k, d in self.domains.items():
            if k not in m.param_names:
                raise ParameterError("domains", f"{who}: '{k}' is not a parameter of "
                                     f"'{m.name}'{_suggest(k, m.param_names)}")
        self.domains = {**{v.name: v.domain for v in m.params}, **self.domains}
        pv = m.param_values(params)
        self.params = {n: check_value(n, float(v), self.domains[n])
                       for n, v in zip(m.param_names, pv)}
        for k in self.vary:
            if k not in self.params:
                raise ParameterError("vary", f"{who}: '{k}' is not a parameter of "
                                     f"'{m.name}'{_suggest(k, m.param_names)}")
        # the engine's (z, p) step, with the accumulators appended to the states
        acc = dict(self.accumulate or {})
        sn = m.state_names
        for k, spec in acc.items():
            if k in sn or k in self.params:
                raise ParameterError("accumulate", f"{who}: '{k}' is already a state or "
                                     "parameter name")
            if not (isinstance(spec, tuple) and len(spec) == 2 and spec[0] in ("max", "sum")
                    and callable(spec[1])):
                raise ParameterError("accumulate", f"{who}: '{k}' must be ('max' or 'sum', "
                                     "signal(x, x_next, p))", spec)
        base = named.autonomous()
        nx, n_p = len(sn), len(self.params)
        if acc:
            xs, xn, ps = ca.SX.sym("x", nx), ca.SX.sym("xn", nx), ca.SX.sym("p", n_p)
            xd, xnd = dict(zip(sn, ca.vertsplit(xs))), dict(zip(sn, ca.vertsplit(xn)))
            pd = dict(zip(self.params, ca.vertsplit(ps))) if n_p else {}
            sig = [ca.SX(spec[1](xd, xnd, pd)) for spec in acc.values()]
            for k, e in zip(acc, sig):
                if e.numel() != 1:
                    raise ParameterError("accumulate", f"{who}: signal '{k}' must be a scalar "
                                         f"expression, got shape {e.shape}")
            signal = ca.Function(f"{named.function.name()}_signals", [xs, xn, ps],
                                 [ca.vertcat(*sig)])
            self.step = with_accumulators(base, signal, [spec[0] for spec in acc.values()],
                                          name=f"{named.function.name()}_acc")
        else:
            self.step = base
        self.state_names = sn + list(acc)
        # the start by name: every state, the accumulators optional (0)
        x0 = self.x0
        if not isinstance(x0, dict):
            raise ParameterError("x0", f"{who}: must be a dict by name (the states: "
                                 f"{', '.join(sn)})", type(x0).__name__)
        for k in x0:
            if k not in self.state_names:
                raise ParameterError("x0", f"{who}: '{k}' is not a state of '{m.name}' (states: "
                                     f"{', '.join(self.state_names)}){_suggest(k, self.state_names)}")
        for k in sn:
            if k not in x0:
                raise ParameterError("x0", f"{who}: no value for state '{k}'")
        self.x0 = np.array([check_value(k, x0.get(k, 0.0)) for k in self.state_names])
        # metrics by name
        if self.metrics is not None:
            if not callable(self.metrics) or isinstance(self.metrics, ca.Function):
                raise ParameterError("metrics", f"{who}: must be a callable metrics(x, p) -> "
                                     "{name: expression} (dicts by name)",
                                     type(self.metrics).__name__)
            zs, ps = ca.SX.sym("x", len(self.state_names)), ca.SX.sym("p", n_p)
            zd = dict(zip(self.state_names, ca.vertsplit(zs)))
            pd = dict(zip(self.params, ca.vertsplit(ps))) if n_p else {}
            out = self.metrics(zd, pd)
            if not isinstance(out, dict) or not out:
                raise ParameterError("metrics", f"{who}: metrics(x, p) must return a non-empty "
                                     "dict {name: expression}")
            exprs = []
            for k, e in out.items():
                e = ca.SX(e)
                if e.numel() != 1:
                    raise ParameterError("metrics", f"{who}: metric '{k}' must be a scalar, got "
                                         f"shape {e.shape}")
                exprs.append(e)
            self.metrics = ca.Function(f"{_c_ident(self.name)}_metrics", [zs, ps], exprs,
                                       ["x", "p"], list(out))
        self.dt = named.h
        model_units = {v.name: v.unit for v in m.params if v.unit}
        model_units.update({v.name: v.unit for v in m.states if v.unit})
        self.units = {**model_units, **self.units}

    @property
    def param_names(self) -> list:
        return list(self.params)

    @property
    def names_of_states(self) -> list:
        return list(self.state_names)

    @property
    def compiled_metric_names(self) -> list:
        if self.metrics is None:
            return [] if self.post is not None else self.names_of_states
        return [self.metrics.name_out(i) for i in range(self.metrics.n_out())]

    @property
    def metric_names(self) -> list:
        """Compiled metrics (or the final states), then those of ``post``."""
        return self.compiled_metric_names + list(self.post_names if self.post else [])


@dataclasses.dataclass(frozen=True)
class Artefact:
    """The generated C of a whole run and its chunk driver, named by the SHA-256 of the text.

    Only this travels to Dask workers (a few tens of kB, once per worker and sweep);
    :meth:`load` checks the digest, compiles the text once into the local cache (a library
    named by the digest of text, compiler, flags and CasADi version) and loads the driver once
    per process.
    """

    cname: str
    source: bytes
    digest: str
    nx: int
    n_p: int
    n_m: int

    def load(self):
        """The chunk driver of this artefact in this process (compiled and loaded once)."""
        return _load(self)


_ARTEFACTS: dict = {}
_ARTEFACTS_SIZE = 8


def _c_ident(text):
    out = "".join(c if c.isalnum() else "_" for c in text)
    return out if out[:1].isalpha() else f"s_{out}"


def build_artefact(problem: SweepProblem) -> Artefact:
    """Generate the C of the loop's step, of ``out(x_N, p) = metrics(x_N, p)`` and the chunk driver.

    The driver runs N steps of the step (N is a run-time argument: one artefact, and one compile
    per worker, for any horizon), then the metrics (or the final state), one dense column per
    run. Cached per (step, metrics) in this process.
    """
    key = (hash(problem.step), hash(problem.metrics), problem.name, problem.post is not None)
    hit = _ARTEFACTS.get(key)
    if hit is not None:
        return hit[0]
    step = problem.step
    cname = _c_ident(f"sweep_{problem.name}")
    xs, ps = ca.SX.sym("x", step.sparsity_in(0)), ca.SX.sym("p", step.sparsity_in(1))
    S = ca.SX if step.is_a("SXFunction") else ca.MX
    if S is ca.MX:
        xs, ps = ca.MX.sym("x", step.sparsity_in(0)), ca.MX.sym("p", step.sparsity_in(1))
    plain = ca.Function(f"{cname}_step", [xs, ps], [ca.densify(step.call([xs, ps])[0])],
                        ["x", "p"], ["x_next"])
    out = ca.Function(f"{cname}_out", [xs, ps], [_run_outputs(problem, xs, ps)], ["x", "p"],
                      ["metrics"])
    with tempfile.TemporaryDirectory(prefix="gnc_sym_sweep_") as tmp:
        cg = ca.CodeGenerator(cname, codegen.library_options())
        cg.add(plain)
        cg.add(out)
        cg.generate(tmp + "/")
        text = (Path(tmp) / f"{cname}.c").read_text()
    text = codegen.direct_libm(codegen.pair_sin_cos(text))   # as codegen.build_library does
    # the one run driver of gnc_sym.simulate (its Monte Carlo entry, with the metrics after N
    # steps): the same loop as simulate.monte_carlo, here as text that travels to the workers
    source = (text + simulate._driver_source(plain, cname, out=out)).encode()
    art = Artefact(cname=cname, source=source, digest=hashlib.sha256(source).hexdigest(),
                   nx=plain.nnz_in(0), n_p=plain.nnz_in(1), n_m=out.nnz_out(0))
    _ARTEFACTS[key] = (art, problem.step, problem.metrics)  # hold them: their hashes stay valid
    while len(_ARTEFACTS) > _ARTEFACTS_SIZE:
        _ARTEFACTS.pop(next(iter(_ARTEFACTS)))
    return art


def _run_outputs(problem, xN, ps):
    """One dense column per run: the compiled metrics (or x_N), then x_N again for ``post``."""
    parts = []
    if problem.metrics is not None:
        parts += [ca.densify(o) for o in problem.metrics.call([xN, ps])]
    if problem.metrics is None or problem.post is not None:
        parts.append(ca.vec(ca.densify(xN)))     # stored once, whichever needs it
    return ca.vertcat(*parts)


_LOADED: dict = {}
_LOAD_LOCK = threading.Lock()


def _load(art: Artefact):
    with _LOAD_LOCK:
        fn = _LOADED.get(art.digest)
        if fn is not None:
            return fn
        if hashlib.sha256(art.source).hexdigest() != art.digest:
            raise GncError(f"sweep artefact {art.cname}: the C text does not match its digest "
                           f"{art.digest[:12]} (corrupted in transit)")
        lib_path = codegen.compile_source(art.source, art.cname, flags=COMPILE_FLAGS,
                                          symbols=[f"{art.cname}_mc"], openmp=True)
        fn = simulate.bind_mc(ctypes.CDLL(str(lib_path)), art.cname)
        _LOADED[art.digest] = fn
        return fn


# --------------------------------------------------------------------------------------------
# Draws and chunks
# --------------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class _Plan:
    """What a chunk needs besides the artefact: seed, nominal p, x0, the varied parameters."""

    seed: int
    names: tuple
    nominal: np.ndarray
    x0: np.ndarray
    vary: tuple            # ((index in p, Uniform | Normal), ...) in p order
    grid: tuple            # ((index in p, values), ...) first name varies slowest
    reps: int              # draws per grid point
    domains: tuple         # domain of every element of p
    threads: int           # OpenMP threads per chunk (0: the environment's default)
    post: object = None    # post(final by state name, params by name) -> {name: array}
    post_names: tuple = ()
    n_compiled: int = 0    # compiled metrics before the stored final state
    state_names: tuple = ()
    N: int = 1             # steps per run (a run-time argument of the compiled chunk driver)

    @property
    def columns(self) -> list:
        """Indices into p of the swept parameters (grid first, then random), for the results."""
        return [i for i, _ in self.grid] + [i for i, _ in self.vary]


def draw(plan: _Plan, start: int, count: int):
    """Parameter vectors of the runs ``start`` to ``start + count - 1`` and the reason a run cannot fly.

    Run j: grid point ``j // reps`` (row-major over the grid names), and for each random
    parameter, in the order of p, one draw of ``Generator(Philox(key=(j, seed)))``: ``random()``
    for a Uniform, ``standard_normal()`` for a Normal. Returns ``(P, bad)`` with ``P`` of shape
    (count, n_p) (as drawn) and ``bad`` a dict run -> reason (a Normal draw outside the domain,
    or any draw that overflowed to ±inf: that run is not flown, its metrics are NaN).
    """
    P = np.tile(plan.nominal, (count, 1))
    runs = np.arange(start, start + count)
    if plan.grid:
        sizes = [len(v) for _, v in plan.grid]
        point = runs // plan.reps
        for (idx, values), sub in zip(plan.grid, np.unravel_index(point, sizes)):
            P[:, idx] = np.asarray(values)[sub]
    bad = {}
    if plan.vary:
        D = np.empty((count, len(plan.vary)))
        seed = np.uint64(plan.seed)
        for r, j in enumerate(runs):
            g = np.random.Generator(np.random.Philox(key=np.array([j, seed], dtype=np.uint64)))
            for c, (_idx, dist) in enumerate(plan.vary):
                D[r, c] = g.standard_normal() if dist.kind == "normal" else g.random()
        for c, (idx, dist) in enumerate(plan.vary):
            with np.errstate(over="ignore", invalid="ignore"):   # refused below, by reason
                P[:, idx] = dist.values(D[:, c])
            # a Normal may leave the domain, and any draw may overflow to +-inf (a std or a
            # range beyond the largest double): those runs are refused, never flown
            rows = (range(count) if dist.kind == "normal" and plan.domains[idx] != "real"
                    else np.flatnonzero(~np.isfinite(P[:, idx])))
            for r in rows:
                try:
                    check_value(plan.names[idx], P[r, idx], plan.domains[idx])
                except ParameterError:
                    bad.setdefault(int(runs[r]), f"parameter '{plan.names[idx]}' drawn "
                                   f"{P[r, idx]:.6g}, outside its domain "
                                   f"({plan.domains[idx]})")
    return P, bad


def _flyable(plan, P, bad, start):
    """P with the refused runs' rows set to the nominal parameters (their metrics become NaN)."""
    if not bad:
        return P
    P = P.copy()
    for j in bad:
        P[j - start] = plan.nominal
    return P


def run_chunk(art: Artefact, plan: _Plan, start: int, count: int):
    """Draw and run one chunk with the compiled driver (this is one Dask task).

    Returns
    -------
    (start, params, metrics, flags, bad, (wall_s, cpu_s)) with ``params`` (count, n_swept) the
    swept columns of p, ``metrics`` (count, n_m), ``flags`` (count,) the run functions' return
    codes, ``bad`` the runs refused before flying (run -> reason), and the wall and process CPU
    seconds of this chunk's draws and runs (CPU of every OpenMP thread; with one task per worker
    process at a time, CPU / wall is the share of cores the task really got).
    """
    fn = art.load()
    w0, c0 = time.perf_counter(), time.process_time()
    P_drawn, bad = draw(plan, start, count)
    P = np.ascontiguousarray(_flyable(plan, P_drawn, bad, start))
    X0 = np.ascontiguousarray(plan.x0, dtype=float)
    out = np.empty((count, art.n_m))
    flags = np.zeros(count, dtype=np.intc)
    dp = ctypes.POINTER(ctypes.c_double)
    # M runs from one shared x0 (stride 0), p of run j at P + j*n_p, metrics into out; a run's
    # return code goes to flags (the driver's own return value only says whether any failed)
    fn(count, plan.N, X0.ctypes.data_as(dp), 0, P.ctypes.data_as(dp), 0, art.n_p, None, 0, 0,
       None, 0, None, None, 0, None, None, out.ctypes.data_as(dp),
       flags.ctypes.data_as(ctypes.POINTER(ctypes.c_int)), int(plan.threads))
    out = _post(plan, out, P)
    for j in bad:
        out[j - start, :] = np.nan
    return (start, P_drawn[:, plan.columns].copy(), out, flags, bad,
            (time.perf_counter() - w0, time.process_time() - c0))


def _post(plan, out, P):
    """Compiled metrics, then ``plan.post`` evaluated on the stored final states (numpy)."""
    if plan.post is None:
        return out
    k = plan.n_compiled
    final = {n: out[:, k + i] for i, n in enumerate(plan.state_names)}
    params = {n: P[:, i] for i, n in enumerate(plan.names)}
    extra = plan.post(final, params)
    missing = [n for n in plan.post_names if n not in extra]
    if missing:
        raise GncError(f"post returned no metric {', '.join(missing)}")
    cols = [np.broadcast_to(np.asarray(extra[n], dtype=float), (len(out),))
            for n in plan.post_names]
    return np.column_stack([out[:, :k], *cols]) if cols else out[:, :k]


def _run_chunk_vm(problem: SweepProblem, plan: _Plan, start: int, count: int):
    """The same chunk in the CasADi VM (no C compiler): the same N steps of the step for every
    run (:func:`gnc_sym.simulate.monte_carlo` on the VM), then the same metrics Function."""
    from gnc_sym.simulate import monte_carlo

    step = problem.step
    xs, ps = ca.MX.sym("x", step.sparsity_in(0)), ca.MX.sym("p", step.sparsity_in(1))
    plain = ca.Function("sweep_step", [xs, ps], [step.call([xs, ps])[0]], ["x", "p"], ["x_next"])
    outs = ca.Function("sweep_out", [xs, ps], [_run_outputs(problem, xs, ps)]).map(count)
    w0, c0 = time.perf_counter(), time.process_time()
    P, bad = draw(plan, start, count)
    Pf = _flyable(plan, P, bad, start)
    mc = monte_carlo(plain, plan.x0, plan.N, Pf, openmp=False, backend="vm", check_finite=False)
    out = np.array(outs(ca.DM(mc.final.T), ca.DM(Pf.T))).T.reshape(count, -1)
    out = _post(plan, out, _flyable(plan, P, bad, start))
    for j in bad:
        out[j - start, :] = np.nan
    return (start, P[:, plan.columns].copy(), out, np.zeros(count, np.intc), bad,
            (time.perf_counter() - w0, time.process_time() - c0))


def with_accumulators(step: ca.Function, signal: ca.Function, how, names=None,
                      name=None) -> ca.Function:
    """A step that also keeps running maxima / sums of signals, so metrics of a whole run are
    computed in the compiled code without storing the trajectory.

    .. math::
        z = [x; a], \\qquad z^+ = \\big[\\mathrm{step}(x, p);\\
        a_i \\oplus_i s_i(x, x^+, p)\\big], \\qquad \\oplus_i \\in \\{\\max, +\\}

    Parameters
    ----------
    step : casadi.Function
        ``(x, p) -> x_next[, ...]``.
    signal : casadi.Function
        ``(x, x_next, p) -> s`` (a column of signals, e.g. ``|y_e(x_next)|`` or a waypoint
        switch ``k_next != k``).
    how : sequence of {"max", "sum"}
        One per signal.
    names : sequence of str, optional
        Names of the accumulators (appended to the state names by the caller).

    Returns
    -------
    casadi.Function
        ``(z, p) -> z_next`` with ``z = [x; a]``; start the accumulators at the value that is
        neutral for the run (e.g. 0 for a maximum of absolute values, 0 for a count).
    """
    how = list(how)
    n_s = signal.nnz_out(0)
    if len(how) != n_s or any(h not in ("max", "sum") for h in how):
        raise ParameterError("how", f"must give 'max' or 'sum' for each of {n_s} signals", how)
    nx = step.nnz_in(0)
    z = ca.SX.sym("z", nx + n_s) if step.is_a("SXFunction") and signal.is_a("SXFunction") \
        else ca.MX.sym("z", nx + n_s)
    S = type(z)
    p = S.sym("p", step.sparsity_in(1))
    x, a = z[:nx], z[nx:]
    x_next = step.call([x, p])[0]
    s = signal.call([x, x_next, p])[0]
    a_next = ca.vertcat(*[ca.fmax(a[i], s[i]) if h == "max" else a[i] + s[i]
                          for i, h in enumerate(how)])
    return ca.Function(name or f"{step.name()}_acc", [z, p], [ca.vertcat(x_next, a_next)],
                       ["x", "p"], ["x_next"])


#: CPU seconds per SX instruction of a compiled step, measured here (UAV loop: 2029 instructions,
#: ~0.6 us per step); only used to size the default chunks.
S_PER_INSTRUCTION = 0.3e-9
#: Wall seconds a task should last by default: the Dask task overhead measured here is ~5-30 ms,
#: so a ~1 s task keeps it near 1 %.
TASK_TARGET_S = 1.0


def run_cost_s(problem: SweepProblem) -> float:
    """Estimated CPU seconds of one run: ``N * instructions * S_PER_INSTRUCTION`` (SX steps;
    MX steps count 10 instructions per call node, a guess)."""
    n = problem.step.n_instructions()
    if not problem.step.is_a("SXFunction"):
        n *= 10
    return problem.N * max(n, 1) * S_PER_INSTRUCTION


#: Steps of the first calibration run (doubled until it takes CALIBRATION_MIN_CPU_S of CPU, or
#: reaches the run's own N), and the CPU time it must reach to be above the clock's noise.
CALIBRATION_STEPS = 2000
CALIBRATION_MIN_CPU_S = 0.02
#: Factor applied to the calibrated time of the runs: the calibration is a single-threaded,
#: warm, uncontended run; OpenMP scheduling, the draws, a loaded machine and cores shared with
#: other work make the real runs slower (measured here: 1.3-2x on a quiet 2-core machine).
TIME_SAFETY = 3.0
#: Bytes kept per run: each stored column (parameters, metrics, final states) as a double, in
#: the result arrays and once more while the per-run table or the statistics are made.
RESULT_COPIES = 2


def calibrate_run_s(problem: SweepProblem, plan, art=None) -> float:
    """Seconds of one run of ``problem``, measured on the artefact that will fly it.

    One run of :math:`n` steps (:data:`CALIBRATION_STEPS`, doubled until it takes at least
    :data:`CALIBRATION_MIN_CPU_S` of process CPU time or reaches N) at the nominal parameters,
    one thread; with :math:`t(n)` its process CPU time (not the wall time: the estimate, and
    so a refusal, must not depend on how loaded the machine is at that moment), the cost of a
    run is :math:`t_\\mathrm{run} = N\\, t(n) / n`. ``art``: the loaded :class:`Artefact`
    (``None`` measures the CasADi VM, as the sweep would run without a compiler). Costs a few milliseconds to a few tenths of a second.
    """
    n = max(1, min(CALIBRATION_STEPS, plan.N))
    cal = dataclasses.replace(plan, vary=(), grid=(), reps=1, threads=1, post=None,
                              post_names=())
    while True:
        c = dataclasses.replace(cal, N=n)
        c0 = time.process_time()
        if art is not None:
            run_chunk(art, c, 0, 1)
        else:
            _run_chunk_vm(problem, c, 0, 1)
        cpu = time.process_time() - c0
        if cpu >= CALIBRATION_MIN_CPU_S or n >= plan.N:
            return max(cpu, 1e-9) / n * plan.N
        n = min(plan.N, 2 * n)


def check_size(problem: SweepProblem, plan, total: int, workers: int = 1,
               force_large: bool = False, run_s: float | None = None) -> float:
    """Refuse, before any run, a sweep beyond the memory budget or the time limit.

    Memory: :math:`\\mathrm{total} \\times (n_\\mathrm{swept} + n_\\mathrm{metrics} + n_x)
    \\times 8\\,\\mathrm{B} \\times` :data:`RESULT_COPIES` against
    :func:`gnc_sym.io.memory_budget` (never lifted). Time:
    :math:`\\mathrm{total} \\times t_\\mathrm{run} \\times` :data:`TIME_SAFETY`
    :math:`/ \\min(\\mathrm{workers}, \\mathrm{cores}, \\mathrm{total})` against :func:`gnc_sym.io.time_limit`
    (``force_large`` lifts it), with :math:`t_\\mathrm{run}` = ``run_s`` (from
    :func:`calibrate_run_s`) or, before the artefact exists, the static :func:`run_cost_s`
    (a lower bound: it refuses only what is surely too long). One line naming the parameter
    (``runs``, ``runs, grid``, ``runs, steps``), the estimate and the limit
    (:func:`gnc_sym.io.check_work`). Returns the estimated seconds.
    """
    from gnc_sym.io import check_work

    cols = len(plan.columns) + len(problem.metric_names) + len(problem.names_of_states)
    nbytes = float(total) * cols * 8 * RESULT_COPIES
    name = "runs, grid" if plan.grid else "runs"
    workers = max(1, int(workers or 1))
    par = max(1, min(workers, int(total), os.cpu_count() or 1))   # a run is not split
    measured = run_s is not None
    run_s = run_s if measured else run_cost_s(problem)
    seconds = float(total) * run_s * (TIME_SAFETY if measured else 1.0) / par
    what = (f"{total:.3g} runs x {problem.N:.3g} steps ({cols} stored values per run, {workers} "
            f"worker(s), {'measured' if measured else 'static estimate'} {run_s:.3g} s per run"
            + (f" x safety {TIME_SAFETY:g}" if measured else "") + ")")
    check_work(name, what, nbytes=nbytes)
    check_work(f"{name}, steps", what, seconds=seconds, force_large=force_large)
    return seconds


def default_chunk(runs: int, workers: int = 1, run_s: float | None = None) -> int:
    """Runs per chunk when not given (it never changes the results).

    ``min(ceil(TASK_TARGET_S / run_s), ceil(runs / (4 * workers)), MAX_DEFAULT_CHUNK)``, at
    least 1: tasks of about a second (the task overhead stays ~1 %), but at least 4 tasks per
    worker (load balance; a lost worker costs a few tasks), and at most MAX_DEFAULT_CHUNK runs.
    """
    balance = math.ceil(runs / (4 * max(1, workers)))
    target = math.ceil(TASK_TARGET_S / run_s) if run_s else MAX_DEFAULT_CHUNK
    return int(max(1, min(target, balance, MAX_DEFAULT_CHUNK)))


# --------------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------------

@dataclasses.dataclass
class SweepResult:
    """Per-run parameters and metrics by name, failures with their reason, and the run's record.

    Attributes
    ----------
    name : str
        Problem (scenario) name.
    runs, seed : int
        Number of runs and the seed.
    params : dict of str to numpy.ndarray
        The swept parameters, one value per run (shape (runs,)).
    metrics : dict of str to numpy.ndarray
        The metrics, one value per run (NaN for a failed run).
    failures : dict of int to str
        Failed runs and why (drawn outside the domain, evaluation error, non-finite metric).
    worst_metric : str
        The metric whose largest value marks the worst run.
    backend : str
        ``"local"`` (OpenMP in this process), ``"local-vm"`` (no compiler), ``"dask-local"``
        (a LocalCluster) or ``"dask"`` (an existing scheduler).
    workers, chunk : int
        Dask workers (1 locally) and runs per chunk.
    wall_time_s : float
        Wall time of the runs (drawing, running, gathering; not compiling or connecting).
    compile_s : float
        Time to generate and compile (or find) the artefact here.
    digest : str
        SHA-256 of the artefact's C text.
    task_s, task_cpu_s : float
        Sums over the chunks of the wall and CPU seconds spent inside them (drawing and running,
        measured where they ran): ``wall_time_s * workers - task_s`` is the time the workers
        waited for the scheduler, the data and Python (the task overhead).
    """

    name: str
    runs: int
    seed: int
    params: dict
    metrics: dict
    failures: dict
    worst_metric: str
    backend: str = "local"
    workers: int = 1
    chunk: int = 1
    wall_time_s: float = 0.0
    compile_s: float = 0.0
    digest: str = ""
    task_s: float = 0.0
    task_cpu_s: float = 0.0

    @property
    def ok(self) -> np.ndarray:
        """Mask of the runs that flew and gave finite metrics."""
        mask = np.ones(self.runs, bool)
        if self.failures:
            mask[list(self.failures)] = False
        return mask

    def stats(self) -> dict:
        """``{metric: {"mean", "p05", "p50", "p95", "max"}}`` over the runs that did not fail
        (percentiles by linear interpolation, numpy's default; NaN when every run failed)."""
        ok = self.ok
        out = {}
        for n, v in self.metrics.items():
            e = v[ok]
            if e.size == 0:
                out[n] = {k: math.nan for k in ("mean", "p05", "p50", "p95", "max")}
                continue
            p05, p50, p95 = np.percentile(e, [5, 50, 95])
            out[n] = {"mean": float(e.mean()), "p05": float(p05), "p50": float(p50),
                      "p95": float(p95), "max": float(e.max())}
        return out

    def worst(self) -> dict:
        """The run with the largest ``worst_metric`` among those that did not fail."""
        ok = self.ok
        if not ok.any():
            return {"run": None, "metric": self.worst_metric, "value": math.nan,
                    "params": {}, "metrics": {}}
        v = np.where(ok, self.metrics[self.worst_metric], -np.inf)
        j = int(np.argmax(v))
        return {"run": j, "metric": self.worst_metric, "value": float(v[j]),
                "params": {n: float(a[j]) for n, a in self.params.items()},
                "metrics": {n: float(a[j]) for n, a in self.metrics.items()}}

    def summary(self) -> dict:
        """The CLI's ``montecarlo`` object: runs, seed, backend, workers, wall_time_s, failed,
        metrics (statistics), worst."""
        return {"runs": self.runs, "seed": self.seed, "backend": self.backend,
                "workers": self.workers, "wall_time_s": self.wall_time_s,
                "failed": len(self.failures), "metrics": self.stats(), "worst": self.worst()}

    def to_csv(self, path, force: bool = False) -> Path:
        """One row per run: ``run``, the swept parameters, the metrics, ``failure`` (empty when
        the run flew); ``%.17g``. Written whole (temporary file, then :func:`os.replace`);
        refuses an existing file unless ``force``."""
        path = Path(path)
        refuse_existing_file(path, force=force)
        pn, mn = list(self.params), list(self.metrics)
        P = np.column_stack([self.params[n] for n in pn]) if pn else np.empty((self.runs, 0))
        Mx = np.column_stack([self.metrics[n] for n in mn])
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
        try:
            with open(tmp, "w", newline="") as fh:     # the umask's permissions, as the final file
                w = csv.writer(fh)
                w.writerow(["run", *pn, *mn, "failure"])
                for j in range(self.runs):
                    w.writerow([j, *(f"{v:.17g}" for v in P[j]), *(f"{v:.17g}" for v in Mx[j]),
                                self.failures.get(j, "")])
            os.replace(tmp, path)
        except OSError as e:     # a full disk: the user's file by name, never the temporary
            raise OSError(e.errno, e.strerror, str(path)) from None
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        return path


# --------------------------------------------------------------------------------------------
# Dask
# --------------------------------------------------------------------------------------------

def _need_distributed(what):
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise GncError(f"{what} needs Dask distributed, which is not installed: "
                       f"pip install 'gnc_sym[{DISTRIBUTED_EXTRA}]'") from None
    return distributed


def supported_schemes() -> dict:
    """Scheduler address schemes this install can use: {scheme: None} for the usable ones,
    and the reason for those distributed knows but that cannot be used here."""
    import importlib.util

    out = {"tcp": None}
    out["ucx"] = None if importlib.util.find_spec("ucp") or importlib.util.find_spec(
        "distributed_ucxx") else "needs ucx-py (UCX), which is not installed"
    out["tls"] = ("needs TLS certificates (distributed.Security), which gnc-sym does not "
                  "configure; use tcp:// (e.g. through an SSH tunnel)")
    out["inproc"] = "is in-process only; give a tcp:// address of a running scheduler"
    out["ws"] = out["wss"] = "is not supported by gnc-sym; use tcp://"
    return out


def _check_scheme(addr):
    scheme = addr.split("://", 1)[0].lower() if "://" in addr else "tcp"
    schemes = supported_schemes()
    usable = ", ".join(f"{k}://" for k, why in schemes.items() if why is None)
    if scheme not in schemes:
        raise ParameterError("scheduler", f"unknown address scheme '{scheme}://' (usable here: "
                                          f"{usable})", addr)
    if schemes[scheme] is not None:
        raise ParameterError("scheduler", f"'{scheme}://' {schemes[scheme]} (usable here: "
                                          f"{usable})", addr)


_DASK_LOGGERS = ("distributed", "distributed.client", "distributed.scheduler",
                 "distributed.worker", "distributed.nanny", "distributed.core",
                 "distributed.comm", "distributed.batched", "tornado", "asyncio")


class connect:
    """Context manager giving ``(client, backend, workers)`` for a sweep.

    ``scheduler="tcp://host:port"``: a client of that scheduler (``backend "dask"``), refused
    in one line when it does not answer within ``timeout`` seconds or has no worker within
    ``timeout``; ``workers=K``: a ``LocalCluster`` of K processes of one thread each (``backend
    "dask-local"``), closed on exit; neither: ``(None, "local", 1)``.
    """

    def __init__(self, scheduler=None, workers=None, timeout=5.0):
        if scheduler is not None and workers is not None:
            raise ParameterError("scheduler", "give --scheduler or --workers, not both")
        if workers is not None and (isinstance(workers, bool) or int(workers) != workers
                                    or workers < 1):
            raise ParameterError("workers", "must be an integer >= 1", workers)
        try:
            timeout = float(timeout)
        except (TypeError, ValueError):
            raise ParameterError("timeout", "must be a number of seconds", timeout) from None
        if not (math.isfinite(timeout) and timeout > 0):
            raise ParameterError("timeout", "must be a finite number of seconds > 0", timeout)
        self.scheduler, self.workers, self.timeout = scheduler, workers, timeout
        self.client = self.cluster = None
        if scheduler is not None or workers is not None:
            _need_distributed("--scheduler" if scheduler is not None else "--workers")
        if scheduler is not None:
            _check_scheme(str(scheduler))

    def __enter__(self):
        if self.scheduler is None and self.workers is None:
            return None, "local", 1
        import logging

        # a lost worker or scheduler is reported in one line (DistributedFailure); Dask's own
        # ERROR lines and tracebacks about it would otherwise follow a run that recovered
        self._levels = {n: logging.getLogger(n).level for n in _DASK_LOGGERS}
        for n in _DASK_LOGGERS:
            logging.getLogger(n).setLevel(logging.CRITICAL)

        from distributed import Client, LocalCluster

        if self.scheduler is not None:
            addr = str(self.scheduler)
            try:
                self.client = Client(addr, timeout=self.timeout)
            except ValueError:
                raise ParameterError("scheduler", "must be a Dask scheduler address such as "
                                     "tcp://host:8786", addr) from None
            except (OSError, TimeoutError) as e:
                raise GncError(f"scheduler '{addr}': not reachable within {self.timeout:g} s "
                               f"({type(e).__name__})") from None
            try:
                self.client.wait_for_workers(1, timeout=self.timeout)
            except (TimeoutError, OSError):
                self.client.close()
                raise GncError(f"scheduler '{addr}': no worker joined within "
                               f"{self.timeout:g} s") from None
            n = len(self.client.scheduler_info(n_workers=-1)["workers"])
            return self.client, "dask", n
        try:
            self.cluster = LocalCluster(n_workers=int(self.workers), threads_per_worker=1,
                                        processes=True, dashboard_address=None,
                                        silence_logs=logging.CRITICAL)
        except (OSError, RuntimeError, TimeoutError) as e:
            raise GncError(f"could not start a Dask LocalCluster of {self.workers} worker "
                           f"processes: {e}") from None
        self.client = Client(self.cluster)
        return self.client, "dask-local", int(self.workers)

    def __exit__(self, *exc):
        import contextlib
        import logging

        with contextlib.suppress(Exception):   # a lost scheduler: closing may fail too
            if self.client is not None:
                self.client.close(timeout=self.timeout)
        with contextlib.suppress(Exception):
            if self.cluster is not None:
                self.cluster.close(timeout=self.timeout)
        for n, lvl in getattr(self, "_levels", {}).items():
            logging.getLogger(n).setLevel(lvl)
        return False


class DistributedFailure(GncError):
    """Dask lost the scheduler or workers during a sweep (one line: what was lost and how many
    runs had finished). ``partial`` is then the :class:`SweepResult` of the finished runs (the
    others are failures "not run: ..."), set by :func:`sweep`; None before."""

    def __init__(self, what, done, total):
        self.what, self.done, self.total = what, int(done), int(total)
        self.partial = None
        super().__init__(f"the distributed sweep stopped: {what}; {self.done} of {self.total} "
                         "runs had finished")


#: Seconds to wait for the artefact and the plan to reach every worker (a worker killed during
#: the replication would otherwise keep the scatter waiting for ever).
SCATTER_TIMEOUT_S = 120.0


def _n_workers(client):
    """Workers the scheduler knows now (a call to the scheduler, not the client's cache)."""
    return len(client.nthreads())


def _lost(client, exc):
    """What a Dask exception during a sweep says was lost, or None for a genuine chunk error."""
    from distributed import CancelledError

    try:
        from distributed.scheduler import KilledWorker
    except ImportError:                                   # pragma: no cover
        KilledWorker = ()
    try:
        from distributed.comm.core import CommClosedError
    except ImportError:                                   # pragma: no cover
        CommClosedError = OSError
    text = str(exc)
    if getattr(client, "status", "running") != "running" or "scheduler-connection-lost" in text:
        return "the connection to the Dask scheduler was lost"
    if isinstance(exc, (CancelledError, KilledWorker, CommClosedError, KeyError, OSError,
                        TimeoutError)):
        try:
            n = _n_workers(client)
            left = f"{n} worker(s) left"
        except Exception:                                 # noqa: BLE001 - scheduler gone too
            return "the connection to the Dask scheduler was lost"
        what = ("a worker died while running a chunk" if isinstance(exc, KilledWorker)
                else "Dask worker(s) were lost")
        return f"{what} ({left})"
    return None


#: Poll interval of a sweep's Dask loop (s), and how long it waits with no worker at all
#: before it stops (tasks of a cluster without workers would otherwise wait for ever).
POLL_S = 0.05
NO_WORKER_S = 30.0


def _cancel(client, futures):
    try:
        client.cancel(futures, force=True)
    except Exception:                                     # noqa: BLE001 - scheduler gone
        pass


def _gather_dask(client, art, plan, chunks, on_chunk):
    """Run ``chunks`` as Dask tasks, calling ``on_chunk(result)`` as each one finishes.

    A lost scheduler or lost workers (cancelled futures, a killed worker, a closed connection, a
    replication that does not finish within :data:`SCATTER_TIMEOUT_S`) raise
    :class:`DistributedFailure` naming what was lost and the runs finished; every task still
    queued is cancelled. A chunk's own error, and Ctrl-C, propagate unchanged.
    """
    from distributed import as_completed

    total = sum(c for _s, c in chunks)
    done = [0]
    # one copy per worker; a fresh key per sweep (hash=False): a key derived from the content
    # would be shared with the previous sweep's scatter, whose release may arrive after this
    # one and delete it ("lost dependencies"). The worker recognises the artefact by its digest.
    try:
        art_f = client.scatter(art, broadcast=True, hash=False, timeout=SCATTER_TIMEOUT_S)
        plan_f = client.scatter(plan, broadcast=True, hash=False, timeout=SCATTER_TIMEOUT_S)
    except Exception as e:                                # noqa: BLE001 - classified below
        # a timeout while connected is the replication's own (TimeoutError is an OSError,
        # which _lost would report as lost workers); anything else as _lost classifies it
        if isinstance(e, TimeoutError) and getattr(client, "status", "running") == "running":
            what = ("the compiled loop could not be sent to every worker within "
                    f"{SCATTER_TIMEOUT_S:g} s")
        else:
            what = _lost(client, e)
            if what is None:
                raise
        raise DistributedFailure(what, 0, total) from None
    futures = [client.submit(run_chunk, art_f, plan_f, s, c, pure=False) for s, c in chunks]
    try:
        ac = as_completed(futures)
        alone_since, checked = None, time.monotonic()
        while not ac.is_empty():
            batch = ac.next_batch(block=False)
            if not batch:   # nothing finished: is anybody left to run the rest?
                time.sleep(POLL_S)
                if time.monotonic() - checked < 1.0:
                    continue
                checked = time.monotonic()
                try:
                    n = _n_workers(client)
                except Exception:                         # noqa: BLE001 - a slow answer
                    if getattr(client, "status", "running") not in ("running", "connecting"):
                        raise DistributedFailure("the connection to the Dask scheduler was "
                                                 "lost", done[0], total) from None
                    continue                              # busy scheduler: ask again later
                alone_since = None if n else (alone_since or time.monotonic())
                if alone_since is not None and time.monotonic() - alone_since > NO_WORKER_S:
                    raise DistributedFailure(f"every Dask worker was lost (none joined within "
                                             f"{NO_WORKER_S:g} s)", done[0], total)
                continue
            for fut in batch:
                res = fut.result()
                on_chunk(res)
                done[0] += len(res[2])
    except DistributedFailure:
        _cancel(client, futures)
        raise
    except BaseException as e:  # Ctrl-C or a failed chunk: stop every task still queued or running
        _cancel(client, futures)
        what = _lost(client, e) if isinstance(e, Exception) else None
        if what is None:
            raise
        detail = str(e).strip().splitlines()[0][:120] if str(e).strip() else ""
        raise DistributedFailure(f"{what} [{type(e).__name__}{': ' + detail if detail else ''}]",
                                 done[0], total) from None


# --------------------------------------------------------------------------------------------
# The sweep
# --------------------------------------------------------------------------------------------

def make_plan(problem, runs, seed, vary=None, grid=None, threads=0):
    """Check a sweep's settings against the problem (every refusal, before any run) and return
    ``(plan, total_runs)``: names known, ranges inside their domains, seed and runs valid."""
    names = problem.param_names
    domains = [problem.domains.get(n, "real") for n in names]
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not \
            0 <= seed < 2 ** 64:
        raise ParameterError("seed", "must be an integer in [0, 2**64)", seed)
    if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 1:
        raise ParameterError("runs", "must be an integer >= 1", runs)
    nominal = np.array([float(v) for v in problem.params.values()])
    grid = dict(grid or {})
    merged = {n: d for n, d in problem.vary.items() if n not in grid}  # the grid replaces them
    merged.update(vary or {})
    v_items, g_items = [], []
    for n, d in merged.items():
        if n not in problem.params:
            raise ParameterError(n, f"unknown parameter of {problem.name} "
                                    f"(known: {', '.join(names)})")
        i = names.index(n)
        if d is None:
            continue
        if isinstance(d, (int, float, np.floating, np.integer)) and not isinstance(d, bool):
            nominal[i] = check_value(n, d, domains[i])   # held at this value
            continue
        if n in grid:
            raise ParameterError(n, "is on the grid; it cannot also be drawn at random")
        v_items.append((i, check_range(n, d, domains[i])))
    for n, values in grid.items():
        if n not in problem.params:
            raise ParameterError(n, f"unknown parameter of {problem.name} "
                                    f"(known: {', '.join(names)})")
        i = names.index(n)
        vals = np.array([check_value(n, v, domains[i]) for v in np.atleast_1d(values)])
        if vals.size == 0:
            raise ParameterError(n, "grid needs at least one value")
        g_items.append((i, vals))
    v_items.sort(key=lambda t: t[0])
    points = int(np.prod([len(v) for _, v in g_items])) if g_items else 1
    return _Plan(seed=int(seed), names=tuple(names), nominal=nominal, x0=problem.x0.copy(),
                 vary=tuple(v_items), grid=tuple(g_items), reps=int(runs),
                 domains=tuple(domains), threads=int(threads), post=problem.post,
                 post_names=tuple(problem.post_names if problem.post else ()),
                 n_compiled=len(problem.compiled_metric_names) if problem.metrics is not None
                 else 0, state_names=tuple(problem.names_of_states),
                 N=int(problem.N)), int(runs) * points


def sweep(problem: SweepProblem, runs: int, seed: int = 0, vary=None, grid=None, client=None,
          chunk: int | None = None, threads: int | None = None, backend: str | None = None,
          workers: int | None = None, progress: bool | None = None, on_chunk=None,
          desc: str | None = None, force_large: bool = False) -> SweepResult:
    """Run a Monte Carlo study or a parameter sweep of a compiled closed loop.

    Run j flies :math:`x_N = \\mathrm{step}^{\\circ N}(x_0; p^{(j)})` and reports
    :math:`m(x_N, p^{(j)})`, with :math:`p^{(j)}` the nominal parameters, the grid point of run
    j and the random parameters drawn from ``Philox(key=(j, seed))`` (see :func:`draw`).

    Parameters
    ----------
    problem : SweepProblem
        Step, start, horizon, named parameters, metrics.
    runs : int
        Runs (per grid point when ``grid`` is given), >= 1.
    seed : int
        Seed in [0, 2**64).
    vary : dict of str to Uniform, Normal or float, optional
        Merged over ``problem.vary`` (a float holds the parameter at that value, ``None``
        removes a default variation).
    grid : dict of str to sequence of float, optional
        Values by name; every combination (first name slowest) times ``runs``.
    client : distributed.Client, optional
        Run the chunks as Dask tasks; locally (in this process) when omitted.
    chunk : int, optional
        Runs per chunk (:func:`default_chunk`). Does not change the results.
    threads : int, optional
        OpenMP threads per chunk: default all (local) or 1 per task (Dask, which parallelises
        over tasks; start ``dask worker --nworkers N`` with one process per core).
    backend, workers : optional
        Labels for the record (from :class:`connect`).
    progress : bool, optional
        ``False`` hides the bar (see :mod:`gnc_sym.progress` for when it shows).
    on_chunk : callable, optional
        ``on_chunk(done_runs, total_runs)`` after each chunk (e.g. a test killing a worker).
    force_large : bool
        Run even when the estimated time exceeds :func:`gnc_sym.io.time_limit` (the memory
        budget is never lifted). The size is checked by :func:`check_size` before any work
        (static estimate), then again on the time of one run measured on the built artefact
        (:func:`calibrate_run_s`) before the runs start.

    Returns
    -------
    SweepResult
    """
    from gnc_sym import progress as _progress

    if chunk is not None and (isinstance(chunk, bool) or int(chunk) != chunk or chunk < 1):
        raise ParameterError("chunk", "must be an integer >= 1", chunk)
    if threads is None:
        threads = 1 if client is not None else 0
    plan, total = make_plan(problem, runs, seed, vary, grid, threads)
    n_workers = workers or (len(client.scheduler_info(n_workers=-1)["workers"])
                            if client is not None else 1)
    # in parallel: the Dask workers, or this process's OpenMP threads
    par = n_workers if client is not None else (threads if threads > 0 else os.cpu_count() or 1)
    check_size(problem, plan, total, par, force_large)      # before any work
    chunk = int(chunk) if chunk is not None else default_chunk(total, n_workers,
                                                               run_cost_s(problem))
    chunks = [(s, min(chunk, total - s)) for s in range(0, total, chunk)]

    t0 = time.perf_counter()
    vm = client is None and codegen.find_compiler() is None
    art = None
    here = client is None or codegen.find_compiler() is not None   # can load it here
    if not vm:
        art = build_artefact(problem)
        if here:
            art.load()      # compile (or find) here, outside the timed runs (and to calibrate)
    compile_s = time.perf_counter() - t0
    if vm:
        warnings.warn("no C compiler: the sweep runs in the CasADi VM (same results, slower)",
                      codegen.CodegenFallbackWarning, stacklevel=2)
    # the honest estimate: one run's cost measured on what will fly it, before the runs (in
    # the VM, slower, when Dask workers compile what this process cannot)
    check_size(problem, plan, total, par, force_large,
               run_s=calibrate_run_s(problem, plan, art if here else None))

    n_cols = len(plan.columns)
    P = np.full((total, n_cols), np.nan)
    Mx = np.full((total, len(problem.metric_names)), np.nan)
    got = np.zeros(total, dtype=bool)
    failure = None
    failures: dict = {}
    done = [0]
    busy = [0.0, 0.0]

    with _progress.bar(total=total, desc=desc or f"sweep {problem.name}", unit="run",
                       enabled=progress) as bar:
        def collect(res):
            s, p, m, flags, bad, (t_w, t_c) = res
            busy[0] += t_w
            busy[1] += t_c
            c = len(m)
            P[s:s + c] = p
            Mx[s:s + c] = m
            got[s:s + c] = True
            failures.update(bad)
            for r in np.flatnonzero(flags):
                failures.setdefault(int(s + r), f"evaluation failed (code {int(flags[r])})")
            done[0] += c
            bar.update(c)
            if on_chunk is not None:
                on_chunk(done[0], total)

        t1 = time.perf_counter()
        if client is not None:
            try:
                _gather_dask(client, art, plan, chunks, collect)
            except DistributedFailure as e:   # the finished runs become its partial result
                failure = e
                for j in np.flatnonzero(~got):
                    failures[int(j)] = f"not run ({e.what})"
        else:
            for s, c in chunks:
                collect(_run_chunk_vm(problem, plan, s, c) if vm else run_chunk(art, plan, s, c))
        wall = time.perf_counter() - t1

    names = problem.metric_names
    bad_m = ~np.isfinite(Mx)
    for j in np.flatnonzero(bad_m.any(axis=1)):
        failures.setdefault(int(j), "non-finite metric(s): " + ", ".join(
            n for n, b in zip(names, bad_m[j]) if b))
    worst = problem.worst or names[0]
    if worst not in names:
        raise ParameterError("worst", f"must be a metric ({', '.join(names)})", worst)
    cols = [plan.names[i] for i in plan.columns]
    res = SweepResult(name=problem.name, runs=total, seed=plan.seed,
                       params={n: P[:, k].copy() for k, n in enumerate(cols)},
                       metrics={n: Mx[:, k].copy() for k, n in enumerate(names)},
                       failures=dict(sorted(failures.items())), worst_metric=worst,
                       backend=backend or ("local-vm" if vm else
                                           "local" if client is None else "dask"),
                       workers=int(n_workers), chunk=chunk, wall_time_s=wall,
                       compile_s=compile_s, digest=art.digest if art else "",
                       task_s=busy[0], task_cpu_s=busy[1])
    if failure is not None:
        failure.partial = res
        raise failure
    return res
