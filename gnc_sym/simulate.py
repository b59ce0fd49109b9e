"""Fixed-step simulation: an RK4 step as a CasADi Function, whole runs as mapaccum/fold, Monte Carlo as map.

A model gives the continuous-time right-hand side ``xdot = f(x, u, p)``; integration is the
caller's choice (Fossen's MSS convention, ``x = rk4(@model, h, x, ...)``). Here the classical
fourth-order Runge-Kutta step is itself a :class:`casadi.Function`, so that

- a whole run is one call of a tower of blocks (leaves of a few unrolled steps, levels of at
  most a few hundred calls; like ``step.mapaccum(N)`` but each stored value copied only once
  per level, see :func:`_sim_function`), never unrolled, no per-step Python loop, executed as
  generated C (:mod:`gnc_sym.codegen`, cached) or by the CasADi virtual machine;
- a Monte Carlo study is ``step.fold(N).map(M, "openmp")`` compiled with ``-fopenmp`` (the pip
  wheel's VM runs ``map(..., "openmp")`` serially, so the generated C is what runs in parallel).

Calling convention of a step Function: the first input is the state ``x`` and the first output
``x_next``. Other inputs are, in order, a per-step exogenous input ``u`` (held over the step) and
a constant parameter vector ``p``; see :func:`simulate` for how arrays are matched to them. Further
outputs (e.g. the control ``u`` of :func:`closed_loop_step`) are stored for every step.

References
----------
J. C. Butcher, *Numerical Methods for Ordinary Differential Equations*, 3rd ed., Wiley, 2016,
sec. 23 (the classical RK4 tableau). T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and
Motion Control*, 2nd ed., Wiley, 2021, and the MSS toolbox function ``rk4.m``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import sys
from pathlib import Path

import casadi as ca
import numpy as np

from gnc_sym import codegen
from gnc_sym.errors import ParameterError, SimulationError
from gnc_sym.io import atomic_path

__all__ = ["rk4", "rk4_step", "closed_loop_step", "simulate", "monte_carlo", "SimResult",
           "MonteCarloResult"]


# --------------------------------------------------------------------------------------------
# Steps
# --------------------------------------------------------------------------------------------

def _check_h(h) -> float:
    try:
        h = float(h)
    except (TypeError, ValueError):
        raise ParameterError("h", "must be a number", h) from None
    if not (math.isfinite(h) and h > 0):
        raise ParameterError("h", "must be a finite number > 0", h)
    return h


def _sym_type(*funcs):
    """SX when every Function is an SX graph (cheapest VM, inlined), MX otherwise."""
    return ca.SX if all(f.is_a("SXFunction") for f in funcs) else ca.MX


def rk4(f_of_x, x, h):
    """One classical fourth-order Runge-Kutta step of ẋ = f_of_x(x), inputs held.

    .. math::
        k_1 = f(x),\\quad k_2 = f(x + \\tfrac{h}{2} k_1),\\quad k_3 = f(x + \\tfrac{h}{2} k_2),
        \\quad k_4 = f(x + h k_3),\\qquad x^+ = x + \\tfrac{h}{6}(k_1 + 2 k_2 + 2 k_3 + k_4)

    Generic arithmetic only (Fossen's MSS ``rk4.m``; Butcher 2016, sec. 23): ``x`` and the values
    of ``f_of_x`` may be CasADi expressions (as in :func:`rk4_step`) or numpy arrays (a plain
    numpy reference loop), anything with ``+`` and scalar ``*``.

    Parameters
    ----------
    f_of_x : callable
        x -> ẋ, of the shape of ``x``; every other input held over the step (close over it).
    x : casadi.SX, casadi.MX or numpy.ndarray
        State at the start of the step.
    h : float
        Step length (s).

    Returns
    -------
    The state after one step, of the type of ``x``.

    Examples
    --------
    >>> import numpy as np
    >>> x = rk4(lambda x: -x, np.array([1.0]), 0.1)   # exp(-0.1) = 0.904837418...
    >>> round(float(x[0]), 8)
    0.9048375
    """
    k1 = f_of_x(x)
    k2 = f_of_x(x + h / 2 * k1)
    k3 = f_of_x(x + h / 2 * k2)
    k4 = f_of_x(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def rk4_step(f: ca.Function, h: float, name: str = "rk4_step") -> ca.Function:
    """Classical fourth-order Runge-Kutta step of ``xdot = f(x, u, p)`` with inputs held.

    .. math::
        k_1 = f(x_k, u, p),\\quad k_2 = f(x_k + \\tfrac{h}{2} k_1, u, p),\\quad
        k_3 = f(x_k + \\tfrac{h}{2} k_2, u, p),\\quad k_4 = f(x_k + h k_3, u, p),

        x_{k+1} = x_k + \\tfrac{h}{6}(k_1 + 2 k_2 + 2 k_3 + k_4)

    (Butcher 2016, sec. 23; Fossen's MSS ``rk4.m``). The local error is O(h^5), the global
    error O(h^4).

    Parameters
    ----------
    f : casadi.Function
        Right-hand side; first input the state ``x``, first output ``xdot`` (same shape). Every
        other input (typically ``u`` then ``p``) is held constant over the step; further outputs
        are ignored.
    h : float
        Step length (s), > 0.
    name : str
        Name of the returned Function.

    Returns
    -------
    casadi.Function
        ``name(x, <the other inputs of f>) -> x_next``, input names taken from ``f``.

    Examples
    --------
    >>> import casadi as ca
    >>> x = ca.SX.sym("x"); u = ca.SX.sym("u")
    >>> f = ca.Function("f", [x, u], [-x + u], ["x", "u"], ["xdot"])
    >>> step = rk4_step(f, 0.1)
    >>> round(float(step(1.0, 0.0)), 8)   # exp(-0.1) = 0.904837418...
    0.9048375
    """
    h = _check_h(h)
    if f.n_in() < 1 or f.n_out() < 1:
        raise ValueError(f"{f.name()} needs a state input and an xdot output")
    if f.size_out(0) != f.size_in(0):
        raise ValueError(f"{f.name()}: xdot has shape {f.size_out(0)} but x has {f.size_in(0)}")
    S = _sym_type(f)
    args = [S.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    x, rest = args[0], args[1:]
    x_next = rk4(lambda xx: f.call([xx, *rest])[0], x, h)
    return ca.Function(name, args, [x_next], [f.name_in(i) for i in range(f.n_in())], ["x_next"])


def _takes_p(g: ca.Function, n_without_p: int, role: str) -> bool:
    if g.n_in() == n_without_p:
        return False
    if g.n_in() == n_without_p + 1:
        return True
    raise ValueError(f"{role} {g.name()} must have {n_without_p} or {n_without_p + 1} inputs, "
                     f"has {g.n_in()}")


def closed_loop_step(f: ca.Function, controller: ca.Function, h: float,
                     update: ca.Function | None = None,
                     name: str = "closed_loop_step") -> ca.Function:
    """One RK4 step of a closed loop: discrete update, control law at the start, RK4 with u held.

    .. math::
        x_k^+ = \\mathrm{update}(x_k, p), \\qquad u_k = \\kappa(x_k^+, p), \\qquad
        x_{k+1} = \\mathrm{RK4}_h\\big(f(\\cdot, u_k, p),\\, x_k^+\\big)

    with the RK4 step of :func:`rk4_step` (Butcher 2016, sec. 23). The update handles logic
    states kept in ``x`` (e.g. the active waypoint index switched inside the circle of acceptance,
    checked at the start of each step before the guidance); their ``xdot`` in ``f`` is zero.
    This is the zero-order-hold sampled controller of Fossen (2021), sec. 12 simulation loops.

    Parameters
    ----------
    f : casadi.Function
        Plant ``(x, u) -> xdot`` or ``(x, u, p) -> xdot``.
    controller : casadi.Function
        Control law ``(x) -> u`` or ``(x, p) -> u`` (guidance included).
    h : float
        Step length (s), > 0.
    update : casadi.Function, optional
        Discrete update ``(x) -> x_plus`` or ``(x, p) -> x_plus``; identity when omitted.
    name : str
        Name of the returned Function.

    Returns
    -------
    casadi.Function
        ``name(x, p) -> (x_next, u)``; ``u`` is the control applied over the step. ``p`` has the
        shape the Functions that take it share (0-by-1 when none does).
    """
    h = _check_h(h)
    funcs = [f, controller] + ([update] if update is not None else [])
    uses_p = [_takes_p(f, 2, "plant"), _takes_p(controller, 1, "controller")]
    if update is not None:
        uses_p.append(_takes_p(update, 1, "update"))
    p_sp = None
    for g, uses, idx in zip(funcs, uses_p, (2, 1, 1)):
        if uses:
            sp = g.sparsity_in(idx)
            if p_sp is not None and sp.size() != p_sp.size():
                raise ValueError(f"parameter shapes differ: {p_sp.size()} vs {sp.size()} "
                                 f"({g.name()})")
            p_sp = sp if p_sp is None else p_sp
    if controller.size_out(0) != f.size_in(1):
        raise ValueError(f"controller output {controller.size_out(0)} does not match plant input "
                         f"u {f.size_in(1)}")
    S = _sym_type(*funcs)
    x = S.sym(f.name_in(0), f.sparsity_in(0))
    p = S.sym("p", p_sp if p_sp is not None else ca.Sparsity.dense(0, 1))

    def call(g, uses, *a):
        return g.call([*a, p] if uses else list(a))[0]

    x_plus = call(update, uses_p[2], x) if update is not None else x
    u = call(controller, uses_p[1], x_plus)
    x_next = rk4(lambda xx: call(f, uses_p[0], xx, u), x_plus, h)
    return ca.Function(name, [x, p], [x_next, u], [f.name_in(0), "p"], ["x_next", f.name_in(1)])


# --------------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------------

@dataclasses.dataclass
class SimResult:
    """Trajectory of a simulation.

    Attributes
    ----------
    t : numpy.ndarray, shape (N+1,)
        Times ``k * dt`` (step indices when ``dt`` is None).
    x : numpy.ndarray, shape (N+1, nx)
        States; row 0 is ``x0``, row k the state after k steps.
    names : list of str
        State names, one per column of ``x``.
    dt : float or None
        Step length.
    outputs : dict of str to numpy.ndarray
        Further step outputs, one row per step (N rows; row k is the value during step k).
    backend : str
        ``"c"`` (generated C) or ``"vm"`` (CasADi virtual machine) - what actually ran.
    """

    t: np.ndarray
    x: np.ndarray
    names: list
    dt: float | None
    outputs: dict = dataclasses.field(default_factory=dict)
    backend: str = "vm"

    def __getitem__(self, name: str) -> np.ndarray:
        """State trajectory by name (shape (N+1,)), or a further output by name."""
        if name in self.names:
            return self.x[:, self.names.index(name)]
        if name in self.outputs:
            return self.outputs[name]
        raise KeyError(name)

    def as_dict(self) -> dict:
        """``{"t": t, <state name>: column, ..., <output name>: array, ...}``."""
        d = {"t": self.t}
        d.update({n: self.x[:, i] for i, n in enumerate(self.names)})
        d.update(self.outputs)
        return d

    def final(self) -> dict:
        """Final state as ``{name: float}``."""
        return {n: float(v) for n, v in zip(self.names, self.x[-1])}

    def to_csv(self, path, force: bool = False, overwrite: bool | None = None) -> Path:
        """Write ``t`` and the states as CSV (header ``t,<names>``, ``%.17g``), whole or not at all.

        Refuses an existing file unless ``force`` (``overwrite`` is its older name), a folder or a
        missing folder (raises :class:`OutputExistsError` before writing anything); the rows go
        to a temporary file beside ``path`` that is renamed onto it when complete
        (:func:`gnc_sym.io.atomic_path`).
        """
        if overwrite is not None:
            force = bool(overwrite) or force
        path = Path(path)
        with atomic_path(path, force=force) as tmp:
            data = np.column_stack([self.t, self.x])
            np.savetxt(tmp, data, delimiter=",", fmt="%.17g",
                       header=",".join(["t", *self.names]), comments="")
        return path


@dataclasses.dataclass
class MonteCarloResult:
    """Final states (and optionally stored trajectories) of M runs.

    Attributes
    ----------
    final : numpy.ndarray, shape (M, nx)
        State after N steps, one row per run.
    names : list of str
        State names.
    trajectories : dict of str to numpy.ndarray, shape (M, N+1)
        The stored states (``store``), initial value first.
    backend : str
        ``"c"`` or ``"vm"``; ``parallel`` is ``"openmp"`` or ``"serial"``.
    """

    final: np.ndarray
    names: list
    trajectories: dict = dataclasses.field(default_factory=dict)
    backend: str = "vm"
    parallel: str = "serial"

    def final_dict(self) -> dict:
        """Final states by name, each an array of shape (M,)."""
        return {n: self.final[:, i] for i, n in enumerate(self.names)}


# --------------------------------------------------------------------------------------------
# Runs
# --------------------------------------------------------------------------------------------

def _check_n(N) -> int:
    if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 1:
        raise ParameterError("N", "must be an integer >= 1", N)
    return int(N)


def _check_backend(backend) -> str:
    if backend not in ("c", "vm"):
        raise ParameterError("backend", "must be 'c' or 'vm'", backend)
    return backend


def _state_names(step: ca.Function, state_names) -> list:
    nx = step.nnz_in(0)
    if state_names is None:
        base = step.name_in(0)
        return [base] if nx == 1 else [f"{base}[{i}]" for i in range(nx)]
    names = list(state_names)
    if len(names) != nx:
        raise ParameterError("state_names", f"must have {nx} names", names)
    return names


def _column(value, size: int, label: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size != size:
        raise ParameterError(label, f"must have {size} elements", arr.shape)
    return arr


def _roles(step: ca.Function, have_inputs: bool, have_params: bool) -> tuple:
    """Indices (u_index, p_index) of the per-step input and the constant parameters, or None."""
    n = step.n_in()
    if step.size_out(0) != step.size_in(0):
        raise ValueError(f"{step.name()}: x_next {step.size_out(0)} differs from x "
                         f"{step.size_in(0)}")
    if n == 1:
        roles = (None, None)
    elif n == 2:
        if have_inputs and have_params:
            raise ParameterError("inputs", f"{step.name()} has one input besides x; give inputs "
                                 "or params, not both")
        roles = (1, None) if have_inputs else (None, 1)
    elif n == 3:
        roles = (1, 2)
    else:
        raise ValueError(f"{step.name()} has {n} inputs; a step takes (x[, u][, p])")
    u_idx, p_idx = roles
    if have_inputs and u_idx is None:
        raise ParameterError("inputs", f"{step.name()} takes no per-step input")
    if have_params and p_idx is None:
        raise ParameterError("params", f"{step.name()} takes no parameters")
    for idx, given, label in ((u_idx, have_inputs, "inputs"), (p_idx, have_params, "params")):
        if idx is not None and not given and step.nnz_in(idx) > 0:
            raise ParameterError(label, f"required by {step.name()} "
                                 f"(input {step.name_in(idx)!r}, {step.nnz_in(idx)} values)")
    return roles


def _per_step(inputs, step, idx, N) -> np.ndarray:
    """(N, nu) array -> nu-by-N matrix, column k used during step k."""
    nu = step.nnz_in(idx)
    arr = np.asarray(inputs, dtype=float)
    if arr.ndim == 1 and nu == 1:
        arr = arr[:, None]
    if arr.shape != (N, nu):
        raise ParameterError("inputs", f"must have shape ({N}, {nu})", arr.shape)
    if not step.sparsity_in(idx).is_dense() or step.size2_in(idx) != 1:
        raise ValueError(f"per-step input {step.name_in(idx)!r} must be a dense column")
    return arr.T


#: Unrolled steps per leaf block are chosen so that a leaf has about this many SX instructions.
_LEAF_INSTRUCTIONS = 2000
#: Largest number of calls of an inner block in one level of the run's tower.
_LEVEL_CALLS = 400


def _leaf_size(step: ca.Function, N: int) -> int:
    """Steps unrolled into one leaf block: ~_LEAF_INSTRUCTIONS SX instructions, 10 for MX."""
    if step.is_a("SXFunction"):
        return max(1, min(N, 64, _LEAF_INSTRUCTIONS // max(1, step.n_instructions())))
    return min(N, 10)


def _sim_function(step: ca.Function, N: int, u_idx, p_idx, leaf=None,
                  calls=None) -> ca.Function:
    """Named Function of a whole run: (x0[, U][, p]) -> (Y, x_N), never unrolled past a block.

    ``Y`` is ny-by-N with column k = [x_{k+1}; vec(y_k) for every further output] (dense), so
    that every stored value is written once per level (CasADi's ``mapaccum`` of 10^6 steps
    copies it through six nested levels and keeps the non-accumulated outputs of a level alive
    until its end, the size of the whole trajectory). The run is a tower of blocks:

    - a leaf block unrolls ``leaf`` steps (for an SX step in SX, so the C writes each stored
      value straight into its place and the compiler sees several steps at once);
    - a level calls an inner block at most ``calls`` times in sequence, its final state as a
      separate output (the accumulator), then at most one smaller block for the remainder.

    With the defaults, 10^6 steps of a ~170-instruction step are leaves of 11 steps under two
    levels of ~300 calls (two copies of each stored value; work memory a few blocks).
    ``p`` is passed to every block as is (not repeated N times); ``U`` is sliced per block.
    """
    B = leaf or _leaf_size(step, N)
    C = calls or _LEVEL_CALLS
    n_blocks = -(-N // B)
    depth = max(1, math.ceil(math.log(n_blocks) / math.log(C) - 1e-9)) if n_blocks > 1 else 1
    c = max(2, math.ceil(n_blocks ** (1.0 / depth) - 1e-9))
    units = [B]
    while units[-1] < N:
        units.append(units[-1] * c)
    nu = step.size1_in(u_idx) if u_idx is not None else 0
    base = f"{step.name()}_{N}"
    top = f"sim_{step.name()}_{N}"
    names_in = ["x0"] + [step.name_in(i) for i in (u_idx, p_idx) if i is not None]
    memo: dict = {}

    def signature(S, n):
        x = S.sym("x", step.sparsity_in(0))
        U = S.sym(step.name_in(u_idx), nu, n) if u_idx is not None else None
        p = S.sym(step.name_in(p_idx), step.sparsity_in(p_idx)) if p_idx is not None else None
        return x, U, p

    def make(name, x, U, p, Y, x_end):
        return ca.Function(name, [a for a in (x, U, p) if a is not None], [Y, x_end],
                           names_in, ["y", "x_end"])

    def leaf_block(n, name):
        S = _sym_type(step)
        x, U, p = signature(S, n)
        cols, xx = [], x
        for k in range(n):
            call = [xx]
            for i in range(1, step.n_in()):
                if i == u_idx:
                    call.append(U[:, k])
                elif i == p_idx:
                    call.append(p)
                else:  # zero-size input
                    call.append(S(step.size1_in(i), step.size2_in(i)))
            outs = step.call(call)
            xx = outs[0]
            cols.append(ca.vertcat(*[ca.vec(ca.densify(o)) for o in outs]))
        return make(name, x, U, p, ca.horzcat(*cols), xx)

    def block(n, name=None):
        if name is None and n in memo:
            return memo[n]
        name = name or f"{base}_b{n}"
        if n <= B:
            f = leaf_block(n, name)
        else:
            u = max(s for s in units if s < n)
            q, r = divmod(n, u)
            parts = [(block(u), u)] * q + ([(block(r), r)] if r else [])
            x, U, p = signature(ca.MX, n)
            cols, xx, off = [], x, 0
            for g, m in parts:
                args = [xx] + ([U[:, off:off + m]] if U is not None else []) + \
                       ([p] if p is not None else [])
                Y, xx = g.call(args)
                cols.append(Y)
                off += m
            f = make(name, x, U, p, ca.horzcat(*cols), xx)
        if name != top:
            memo[n] = f
        return f

    return block(N, top)


def _build_sim(step, N, u_idx, p_idx, backend):
    sim = _sim_function(step, N, u_idx, p_idx)
    return (sim, *_build(sim, backend))


def _evaluate(fn: ca.Function, args: list) -> np.ndarray:
    """Call a run Function on numpy inputs, its outputs written straight into numpy arrays.

    ``Function.call`` with DM arguments allocates and zero-fills every output and the work
    vector and copies the results into Python DM objects: for a stored trajectory of 10^6 steps
    that costs as much as a third of the run. A :meth:`casadi.Function.buffer` evaluates into
    memory given here (one contiguous (N, ny) array for ``Y``). Returns ``Y`` as (N, ny).
    """
    ny, N = fn.size_out(0)
    Y = np.empty((N, ny))  # C order (N, ny) == column-major ny-by-N
    x_end = np.empty(fn.nnz_out(1))
    buf, run = fn.buffer()
    for i, a in enumerate(args):
        a = np.ascontiguousarray(np.ravel(np.asarray(a, dtype=float), order="F"))
        if a.size != fn.nnz_in(i):
            raise ValueError(f"input {fn.name_in(i)!r} of {fn.name()} needs {fn.nnz_in(i)} values, "
                             f"got {a.size}")
        args[i] = a  # keep it alive while the buffer points at it
        if a.size:
            buf.set_arg(i, memoryview(a))
    buf.set_res(0, memoryview(Y.reshape(-1)))
    buf.set_res(1, memoryview(x_end))
    run()
    if buf.ret() != 0:
        raise SimulationError(f"{fn.name()} failed (return code {buf.ret()})")
    return Y


def _first_nonfinite(x: np.ndarray, t: np.ndarray, names: list, outputs: dict, dt) -> None:
    bad_rows = ~np.all(np.isfinite(x), axis=1)
    k_x = int(np.argmax(bad_rows)) if bad_rows.any() else None
    k_o, out_name = None, None
    for n, v in outputs.items():
        flat = np.asarray(v).reshape(len(v), -1)
        rows = ~np.all(np.isfinite(flat), axis=1)
        if rows.any() and (k_o is None or int(np.argmax(rows)) < k_o):
            k_o, out_name = int(np.argmax(rows)), n
    if k_x is None and k_o is None:
        return
    unit = "s" if dt is not None else "(steps)"
    if k_o is not None and (k_x is None or k_o < k_x):  # output of step k_o is non-finite
        raise SimulationError(
            f"simulation produced NaN/Inf in output '{out_name}' during step {k_o} "
            f"(t = {t[k_o]:.6g} {unit})")
    states = [names[i] for i in np.flatnonzero(~np.isfinite(x[k_x]))]
    what = "NaN" if np.isnan(x[k_x]).any() else "Inf"
    raise SimulationError(
        f"simulation produced {what} at step {k_x} (t = {t[k_x]:.6g} {unit}) in state(s) "
        f"{', '.join(states)}")


def _build(f: ca.Function, backend: str, openmp: bool = False) -> tuple[ca.Function, str]:
    if backend == "vm":
        codegen.note_reuse("vm")
        return f, "vm"
    g = codegen.compile_function(f, openmp=openmp)
    return g, ("vm" if g is f else "c")


# Building a run of 10^6 steps takes about 1 s (the leaves are unrolled in SX), and generating its C
# a few ms more: keep the last few runs of this process. The step itself is held
# in the entry, so its hash (the address of the CasADi object) cannot be reused while cached.
_RUN_CACHE: dict = {}
_RUN_CACHE_SIZE = 8


def _cached(key, build):
    hit = _RUN_CACHE.pop(key, None)
    if hit is None:
        hit = build()
    else:
        codegen.note_reuse(hit[-1])   # what last_compile_was_cache_hit reports
    _RUN_CACHE[key] = hit
    while len(_RUN_CACHE) > _RUN_CACHE_SIZE:
        _RUN_CACHE.pop(next(iter(_RUN_CACHE)))
    return hit


def simulate(step: ca.Function, x0, N: int, params=None, inputs=None, backend: str = "c",
             state_names=None, dt: float | None = None) -> SimResult:
    """Run ``N`` steps of ``step`` in one call of a compiled run Function.

    .. math::
        x_{k+1} = \\mathrm{step}(x_k, u_k, p), \\qquad k = 0, \\dots, N-1

    evaluated as a tower of blocks (the semantics of ``step.mapaccum(N)``: leaves of a few
    unrolled steps, levels of at most a few hundred calls; never unrolled as a whole, no Python
    loop; see :func:`_sim_function`), a named Function run as generated C (:func:`gnc_sym.codegen.compile_function`, cached)
    or by the CasADi VM. With ``step`` from :func:`rk4_step` this is the classical RK4 integration
    (Butcher 2016, sec. 23).

    Parameters
    ----------
    step : casadi.Function
        ``(x) -> x_next``, ``(x, u) -> x_next``, ``(x, p) -> x_next`` or ``(x, u, p) -> x_next``;
        further outputs are stored per step. With two inputs the second one receives ``inputs``
        if given, else ``params``.
    x0 : array_like, shape (nx,)
        Initial state.
    N : int
        Number of steps, >= 1.
    params : array_like, optional
        Constant parameter vector ``p`` (its nonzeros), the same for every step.
    inputs : array_like, shape (N, nu), optional
        Per-step exogenous input, row k held during step k; ``None`` for an autonomous (e.g.
        closed-loop) step.
    backend : {"c", "vm"}
        Generated C (falls back to the VM, with a warning, when there is no compiler) or VM.
    state_names : sequence of str, optional
        Names of the states; default ``x[0]``, ``x[1]``, ... from the step's input name.
    dt : float, optional
        Step length, for ``SimResult.t``; step indices when omitted.

    Returns
    -------
    SimResult

    Raises
    ------
    SimulationError
        A state or output became NaN/Inf; names the first step, its time and the state(s).
    ParameterError
        Bad ``N``, ``backend``, ``dt``, array shapes, or a missing input.
    """
    N = _check_n(N)
    backend = _check_backend(backend)
    if dt is not None:
        dt = _check_h(dt)
    names = _state_names(step, state_names)
    u_idx, p_idx = _roles(step, inputs is not None, params is not None)
    if not step.sparsity_in(0).is_dense():
        raise ValueError(f"state input {step.name_in(0)!r} must be dense")
    nx = step.nnz_in(0)
    x0 = _column(x0, nx, "x0")
    key = ("sim", hash(step), N, u_idx, p_idx, backend)
    _, _sim, fn, used = _cached(key, lambda: (step, *_build_sim(step, N, u_idx, p_idx, backend)))
    args = [x0]
    if u_idx is not None:
        args.append(_per_step(inputs, step, u_idx, N) if inputs is not None
                    else np.zeros((step.size1_in(u_idx), N)))
    if p_idx is not None:
        args.append(_column(params, step.nnz_in(p_idx), "params") if params is not None
                    else np.zeros(0))
    Y = _evaluate(fn, args)  # (N, ny): row k = [x_{k+1}, vec(y_k), ...]
    x = np.vstack([x0[None, :], Y[:, :nx]])
    outputs, off = {}, nx
    for i in range(1, step.n_out()):
        r, c = step.size_out(i)
        arr = Y[:, off:off + r * c].reshape(N, c, r).transpose(0, 2, 1).copy()  # (N, r, c)
        off += r * c
        if c == 1:
            arr = arr[:, :, 0]
            if r == 1:
                arr = arr[:, 0]
        outputs[step.name_out(i)] = arr
    t = np.arange(N + 1) * (dt if dt is not None else 1.0)
    _first_nonfinite(x, t, names, outputs, dt)
    return SimResult(t=t, x=x, names=names, dt=dt, outputs=outputs, backend=used)


def _fold_shared(step: ca.Function, N: int, base: int = 64) -> ca.Function:
    """(x, p) -> x_N with p shared by all steps, in memory O(base * log N).

    ``step.fold(N)`` treats ``p`` as a per-step input (CasADi repeats the column N times) and its
    tower keeps O(N) work memory; inside ``map(M)`` that is M slabs of O(N) doubles. Here the
    parameters ride along in the augmented state z = [x; p] and the single-input step z -> z is
    folded in nested blocks of at most ``base`` steps: N = q*base + r runs fold(base) q times
    (recursively) and then fold(r).
    """
    nx = step.nnz_in(0)
    z = _sym_type(step).sym("z", nx + step.nnz_in(1))  # SX: the unit step is one flat graph
    x = ca.reshape(z[:nx], step.size_in(0))
    p = ca.reshape(z[nx:], step.size_in(1))
    x_next = step.call([x, p])[0]
    unit = ca.Function(f"{step.name()}_z1", [z], [ca.vertcat(ca.vec(x_next), z[nx:])])

    def power(g: ca.Function, count: int, n: int) -> ca.Function:
        """g applied n times, g itself being `count` steps."""
        if n <= base:
            inner = g.fold(n)
            zz = ca.MX.sym("z", z.sparsity())
            return ca.Function(f"{step.name()}_z{count * n}", [zz], [inner.call([zz])[0]])
        q, r = divmod(n, base)
        block = power(g, count, base)
        zz = ca.MX.sym("z", z.sparsity())
        out = power(block, count * base, q).call([zz])[0]
        if r:
            out = power(g, count, r).call([out])[0]
        return ca.Function(f"{step.name()}_z{count * n}", [zz], [out])

    zN = power(unit, 1, N)
    xs, ps = ca.MX.sym("x", step.sparsity_in(0)), ca.MX.sym("p", step.sparsity_in(1))
    out = zN.call([ca.vertcat(ca.vec(xs), ca.vec(ps))])[0]
    return ca.Function(f"fold_{step.name()}_{N}", [xs, ps], [ca.reshape(out[:nx], step.size_in(0))])


@contextlib.contextmanager
def quiet_stderr(active=True):
    """Silence the C-level stderr (file descriptor 2) inside the block, e.g. CasADi's notice."""
    if not active:
        yield
        return
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _build_mc(step, N, M, rows, par, backend):
    """Named Function (x0s nx-by-M, ps np-by-M) -> (xf nx-by-M[, traj]) of run.map(M, par)."""
    nx, n_p = step.nnz_in(0), step.nnz_in(1)
    x_sym = ca.MX.sym("x0", step.sparsity_in(0))
    p_sym = ca.MX.sym("p", step.sparsity_in(1))
    plain = step
    if step.n_out() > 1:  # fold/mapaccum over the state only
        xs, ps = step.mx_in(0), step.mx_in(1)
        plain = ca.Function(f"{step.name()}_x", [xs, ps], [step.call([xs, ps])[0]],
                            [step.name_in(0), step.name_in(1)], ["x_next"])
    if rows:
        X = plain.mapaccum(N).call([x_sym, p_sym])[0]
        outs = [X[:, -1], ca.vec(ca.horzcat(x_sym, X)[rows, :].T)]
    else:
        outs = [_fold_shared(plain, N).call([x_sym, p_sym])[0]]
    run = ca.Function(f"run_{step.name()}_{N}", [x_sym, p_sym], outs)
    # CasADi's pip wheel prints "not compiled with WITH_OPENMP ... serial evaluation" here: that
    # concerns its VM only; the generated C below carries "#pragma omp parallel for". Silenced.
    with quiet_stderr(par == "openmp"):
        mc = run.map(M, par)
    X0s = ca.MX.sym("x0s", nx, M)
    Ps = ca.MX.sym("ps", n_p, M)
    mc_named = ca.Function(f"mc_{par}_{step.name()}_{N}_{M}", [X0s, Ps], mc.call([X0s, Ps]),
                           ["x0", "p"], ["xf"] + (["traj"] if rows else []))
    return _build(mc_named, backend, openmp=(par == "openmp"))


def monte_carlo(step: ca.Function, x0, N: int, params, openmp: bool = True,
                backend: str = "c", store=None, state_names=None,
                check_finite: bool = True) -> MonteCarloResult:
    """Run ``M`` independent simulations of ``N`` steps, one per row of ``params``.

    .. math::
        x^{(j)}_N = \\mathrm{step}^{\\circ N}\\big(x^{(j)}_0; p^{(j)}\\big), \\qquad
        j = 1, \\dots, M

    built as ``run = step.fold(N)`` (``mapaccum`` when ``store`` asks for trajectories) and
    ``run.map(M, "openmp")`` compiled with ``-fopenmp`` (``"serial"`` when ``openmp`` is false),
    in one call (CasADi user guide, "map, mapaccum and fold").

    Parameters
    ----------
    step : casadi.Function
        ``(x, p) -> x_next`` (e.g. from :func:`closed_loop_step`).
    x0 : array_like, shape (nx,) or (M, nx)
        Initial state shared by every run, or one per run.
    N : int
        Steps per run.
    params : array_like, shape (M, np)
        One parameter vector per run.
    openmp : bool
        ``map(M, "openmp")`` and ``-fopenmp`` (default) or ``map(M, "serial")``.
    backend : {"c", "vm"}
        Generated C (default) or the CasADi VM (the pip wheel's VM runs openmp maps serially).
    store : sequence of str, optional
        State names whose whole trajectories are kept (memory M*(N+1) doubles each).
    state_names : sequence of str, optional
        Names of the states.
    check_finite : bool
        Raise :class:`SimulationError` when a final state is NaN/Inf (naming the run).

    Returns
    -------
    MonteCarloResult
    """
    N = _check_n(N)
    backend = _check_backend(backend)
    names = _state_names(step, state_names)
    if step.n_in() != 2:
        raise ValueError(f"{step.name()} must take (x, p) for monte_carlo, has {step.n_in()} "
                         "inputs")
    _roles(step, False, True)
    nx, n_p = step.nnz_in(0), step.nnz_in(1)
    P = np.asarray(params, dtype=float)
    if P.ndim == 1 and n_p == 1:
        P = P[:, None]
    if P.ndim != 2 or P.shape[1] != n_p or P.shape[0] < 1:
        raise ParameterError("params", f"must have shape (M, {n_p})", P.shape)
    M = P.shape[0]
    X0 = np.asarray(x0, dtype=float)
    if X0.ndim == 1:
        X0 = np.tile(_column(X0, nx, "x0"), (M, 1))
    if X0.shape != (M, nx):
        raise ParameterError("x0", f"must have shape ({nx},) or ({M}, {nx})", X0.shape)
    store = list(store or [])
    for s in store:
        if s not in names:
            raise ParameterError("store", f"unknown state (states: {', '.join(names)})", s)
    rows = [names.index(s) for s in store]

    par = "openmp" if openmp else "serial"
    key = ("mc", hash(step), N, M, tuple(rows), par, backend)
    _, fn, used = _cached(key, lambda: (step, *_build_mc(step, N, M, rows, par, backend)))
    res = fn.call([ca.DM(X0.T), ca.DM(P.T)])
    final = np.asarray(res[0]).T.copy()
    traj = {}
    if rows:
        T = np.asarray(res[1]).reshape(N + 1, len(rows), M, order="F")  # (N+1, k, M)
        traj = {s: T[:, i, :].T.copy() for i, s in enumerate(store)}
    if check_finite:
        bad = ~np.all(np.isfinite(final), axis=1)
        if bad.any():
            j = int(np.argmax(bad))
            states = [names[i] for i in np.flatnonzero(~np.isfinite(final[j]))]
            raise SimulationError(f"Monte Carlo run {j} (of {M}) ended with NaN/Inf in state(s) "
                                  f"{', '.join(states)}; rerun it with simulate() to find the step")
    return MonteCarloResult(final=final, names=names, trajectories=traj, backend=used,
                            parallel=par)
