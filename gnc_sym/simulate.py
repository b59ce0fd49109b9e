"""Fixed-step simulation: an RK4 step as a CasADi Function, whole runs and Monte Carlo in one C driver.

A model gives the continuous-time right-hand side ``xdot = f(x, u, p)``; integration is the
caller's choice (Fossen's MSS convention, ``x = rk4(@model, h, x, ...)``). Here the classical
fourth-order Runge-Kutta step is itself a :class:`casadi.Function`, so that

- as generated C, the step is compiled once (cached, :func:`compile_run`) with one C driver
  loop that every compiled run uses (:func:`simulate`, :func:`monte_carlo` and the sweeps of
  :mod:`gnc_sym.sweep`): N, x0, inputs and parameters are run-time values, the trajectory is
  written straight into the arrays returned and scanned for NaN/Inf as it is written, and the
  Monte Carlo runs are a ``#pragma omp parallel for`` over the runs;
- on the CasADi virtual machine (no compiler, or ``backend="vm"``) a whole run is one call of
  a tower of blocks (leaves of a few unrolled steps, levels of at most a few hundred calls;
  like ``step.mapaccum(N)`` but each stored value copied only once per level, see
  :func:`_sim_function`), never unrolled, no per-step Python loop, and a Monte Carlo study is
  ``step.fold(N).map(M)``. Both give the same numbers (the tests compare them bit for bit).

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
import ctypes
import dataclasses
import math
import os
import sys
from pathlib import Path

import casadi as ca
import numpy as np

from gnc_sym import codegen
from gnc_sym.errors import ParameterError, SimulationError
from gnc_sym.io import atomic_path, check_steps

__all__ = ["rk4", "rk4_step", "closed_loop_step", "simulate", "monte_carlo", "SimResult",
           "MonteCarloResult", "Step", "model_step", "compile_run", "CompiledRun", "bind_mc"]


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

def _times(n, dt):
    """The n times ``k * dt`` (s) of rows k = 0 .. n-1 (step indices when ``dt`` is None): the
    bits of ``arange(n) * dt``."""
    t = np.arange(n, dtype=float)
    if dt is not None:
        t *= dt
    return t


@dataclasses.dataclass
class SimResult:
    """Trajectory of a simulation.

    Attributes
    ----------
    t : numpy.ndarray, shape (N+1,)
        Times ``k * dt`` (step indices when ``dt`` is None). :func:`simulate` passes
        ``t=None``: the array is then made on first use (1.6 MB at N = 2e5, a third of a
        millisecond of page faults that a caller reading only ``x`` need not pay).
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
    params : dict
        The parameters the run used, by name (a named :class:`Step` run).
    units : dict
        Units of the states, inputs and outputs by name, where the model declares them (a named
        :class:`Step` run); they go into the CSV header (:meth:`to_csv`).
    """

    t: np.ndarray
    x: np.ndarray
    names: list
    dt: float | None
    outputs: dict = dataclasses.field(default_factory=dict)
    backend: str = "vm"
    params: dict = dataclasses.field(default_factory=dict)
    units: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        if self.t is None:   # made on first use, by __getattr__
            del self.t

    def __getattr__(self, name):
        if name != "t" or "x" not in self.__dict__:
            raise AttributeError(name)
        self.t = _times(self.x.shape[0], self.dt)
        return self.t

    @property
    def h(self):
        """Step length (s); the same as ``dt``."""
        return self.dt

    def __getitem__(self, name: str) -> np.ndarray:
        """State trajectory by name (shape (N+1,)), or an output or input by name (shape (N,))."""
        if name in self.names:
            return self.x[:, self.names.index(name)]
        if name in self.outputs:
            return self.outputs[name]
        raise KeyError(f"no state or output named {name!r} (states: {', '.join(self.names)}; "
                       f"outputs: {', '.join(self.outputs) or 'none'})")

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
        """Write ``t`` and the states as CSV (``%.17g``), whole or not at all.

        The header names each column with its unit where one is known, ``name [unit]`` (``t [s]``
        when the step length is known, ``psi [rad]``; a bare ``name`` otherwise); read it back by
        name with :func:`gnc_sym.io.read_csv`. Refuses an existing file unless ``force``
        (``overwrite`` is its older name), a folder or a missing folder (raises
        :class:`OutputExistsError` before writing anything); the rows go to a temporary file
        beside ``path`` that is renamed onto it when complete (:func:`gnc_sym.io.atomic_path`).
        """
        if overwrite is not None:
            force = bool(overwrite) or force
        path = Path(path)
        with atomic_path(path, force=force) as tmp:
            data = np.column_stack([self.t, self.x])
            units = {"t": "s" if self.dt is not None else "", **self.units}
            head = [f"{n} [{units[n]}]" if units.get(n) else n for n in ["t", *self.names]]
            np.savetxt(tmp, data, delimiter=",", fmt="%.17g", header=",".join(head),
                       comments="")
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
    params : dict
        Per-run parameters by name (a named :class:`Step` run).
    outputs : dict of str to numpy.ndarray
        The step outputs kept per step (``store_outputs``), shape (M, N[, size]).
    """

    final: np.ndarray
    names: list
    trajectories: dict = dataclasses.field(default_factory=dict)
    backend: str = "vm"
    parallel: str = "serial"
    params: dict = dataclasses.field(default_factory=dict)
    outputs: dict = dataclasses.field(default_factory=dict)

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


def _check_step(step) -> ca.Function:
    """The Function of ``step`` (a :class:`Step` or a casadi.Function taking (x[, u][, p]))."""
    fn = step.function if isinstance(step, Step) else step
    if not isinstance(fn, ca.Function):
        raise ParameterError("step", "must be a Step (Model.step(h)) or a casadi.Function "
                             "(x[, u][, p]) -> x_next", type(step).__name__)
    if not 1 <= fn.n_in() <= 3 or fn.n_out() < 1:
        raise ParameterError("step", f"{fn.name()} has {fn.n_in()} inputs and {fn.n_out()} "
                             "outputs; a step takes (x[, u][, p]) and returns x_next first")
    if fn.size_out(0) != fn.size_in(0):
        raise ParameterError("step", f"{fn.name()}: x_next {fn.size_out(0)} differs from x "
                             f"{fn.size_in(0)}")
    return fn


def run_bytes_per_step(fn: ca.Function) -> int:
    """Bytes a run of ``fn`` keeps per step: every output and the per-step input, as doubles,
    three times (the run's result, the trajectory arrays and the named copies); an output is
    kept with all its entries (a sparse one densified, as the runs store it)."""
    per = sum(fn.numel_out(i) for i in range(fn.n_out()))
    per += fn.nnz_in(1) if fn.n_in() >= 2 else 0
    return 3 * 8 * max(per, 1)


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
    n = step.n_in()   # 1 to 3, x_next shaped as x: checked by _check_step before
    if n == 1:
        roles = (None, None)
    elif n == 2:
        if have_inputs and have_params:
            raise ParameterError("inputs", f"{step.name()} has one input besides x; give inputs "
                                 "or params, not both")
        roles = (1, None) if have_inputs else (None, 1)
    else:
        roles = (1, 2)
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


def _dense_entries(step: ca.Function, idx: int, nonzeros: np.ndarray) -> np.ndarray:
    """The nonzeros of input ``idx`` placed as its dense entries, column by column: what the
    dense step of the C driver (:func:`_dense_step`) reads; the zeros between them stay 0."""
    sp = step.sparsity_in(idx)
    if sp.is_dense():
        return nonzeros
    dense = np.zeros(sp.numel())
    dense[np.asarray(sp.find(), dtype=int)] = nonzeros
    return dense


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
    """Steps unrolled into one leaf block: ~_LEAF_INSTRUCTIONS SX instructions (at most 64
    steps, at least one, at most N), 10 for MX (at most N)."""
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
            # every input after x has a role (_roles): the per-step input or the parameters
            call = [xx] + [U[:, k] if i == u_idx else p for i in range(1, step.n_in())]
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


def _build_sim(step, N, u_idx, p_idx):
    return _on_vm(_sim_function(step, N, u_idx, p_idx))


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
    """Raise :class:`SimulationError` at the first NaN/Inf of a finished run (the VM's path; the
    C driver scans as it writes): the output of step k comes before state row k + 1."""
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
    if k_o is not None and (k_x is None or k_o < k_x):  # output of step k_o is non-finite
        _nonfinite_output(out_name, k_o, t, dt)
    _nonfinite_state(x, k_x, t, names, dt)


def _nonfinite_output(name: str, k: int, t: np.ndarray, dt) -> None:
    unit = "s" if dt is not None else "(steps)"
    raise SimulationError(f"simulation produced NaN/Inf in output '{name}' during step {k} "
                          f"(t = {t[k]:.6g} {unit})")


def _nonfinite_state(x: np.ndarray, k: int, t: np.ndarray, names: list, dt) -> None:
    unit = "s" if dt is not None else "(steps)"
    states = [names[i] for i in np.flatnonzero(~np.isfinite(x[k]))]
    what = "NaN" if np.isnan(x[k]).any() else "Inf"
    raise SimulationError(
        f"simulation produced {what} at step {k} (t = {t[k]:.6g} {unit}) in state(s) "
        f"{', '.join(states)}")


def _on_vm(f: ca.Function) -> tuple[ca.Function, str]:
    """``(f, "vm")``: a run Function evaluated on the CasADi VM, noted as no compile for
    :func:`gnc_sym.codegen.last_compile_was_cache_hit` (compiled runs go through
    :func:`compile_run`)."""
    codegen.note_reuse("vm")
    return f, "vm"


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



# --------------------------------------------------------------------------------------------
# Compile once per structure: a generic C driver loop around the generated step
# --------------------------------------------------------------------------------------------

def _dense_step(step: ca.Function) -> ca.Function:
    """``step`` with dense column inputs and outputs (what the C driver indexes into)."""
    if all(step.sparsity_in(i).is_dense() for i in range(step.n_in())) and \
            all(step.sparsity_out(i).is_dense() for i in range(step.n_out())):
        return step
    S = _sym_type(step)
    args = [S.sym(step.name_in(i), step.size_in(i)) for i in range(step.n_in())]
    outs = step.call(args)
    return ca.Function(step.name() + "_dense", args, [ca.densify(o) for o in outs],
                       step.name_in(), step.name_out())


#: Steps of at most this many SX instructions are inlined into each of the driver's loops (and
#: compiled once per target, see :func:`_driver_source`); a larger step is compiled once per
#: target in a wrapper the loops call: its call costs nothing next to its work, and six inlined
#: copies would take gcc six times as long (the UAV loop: 3 s instead of 0.5 s; as a wrapper
#: with two targets 1.3 s).
INLINE_LIMIT = 1000
#: The NaN/Inf scan of a trajectory step adds at most this many values in one written-out sum,
#: more in loops.
SCAN_TERMS = 64


def _driver_source(step: ca.Function, prefix: str, out: ca.Function | None = None) -> str:
    """C99 text of ``<prefix>_traj`` and ``<prefix>_mc`` calling the generated ``step``.

    ``<prefix>_traj(N, a1, s1, a2, s2, X, O, check, bad)``: for k = 0..N-1, the step is called
    with x_k read from row k of ``X`` (row 0 is x_0, filled by the caller) and input i >= 1 read
    at ``a_i + k*s_i`` (stride 0: a constant such as the parameters, stride n: one column per
    step); x_{k+1} is written straight into row k+1 of ``X`` ((N+1) by nx) and further output i
    into row k of ``O[i-1]`` (N by nnz_i): the arrays the caller returns, nothing is copied after
    the run. With ``check``, the values of each step are scanned for NaN/Inf as they are written
    (their sum times 0 is 0 unless one of them is NaN/Inf or the sum overflows; only then are the
    values looked at one by one) and the run stops at the first non-finite value:
    ``bad = {k, i}`` with i the output of step k, or ``{k, 0}`` for state row k (x_0 is row 0);
    the return value is then 2. Returns 0, or 1 with ``bad[0] = k`` when the step failed at
    step k. No allocation: the work vectors are arrays of the sizes CasADi reports.

    ``<prefix>_mc(M, N, X0, x0_stride, a1, s1, r1, a2, s2, r2, XF, nrows, rows, TR, norows,
    orows, TO, OUT, FLAG, threads)``: M independent runs (``#pragma omp parallel for``, static
    schedule, over ``threads`` threads or OpenMP's default when 0, when compiled with -fopenmp),
    run j starting from ``X0 + j*x0_stride`` (stride 0: one shared x0) and reading input i at
    ``a_i + j*r_i + k*s_i``; final states into ``XF`` (M rows, if given), the states listed in
    ``rows`` at every step into ``TR`` (M by (N+1) by nrows), the stored outputs ``orows`` into
    ``TO``, and, when ``out`` (a Function ``(x_N, p) -> metrics`` generated in the same file) is
    given, ``out(x_N, p_j)`` into ``OUT + j*nnz`` (the sweep's metrics); ``FLAG[j]`` (if given)
    is run j's return code. Each thread's work arrays and state buffers live on its own stack;
    a run writes only its own rows. This one driver serves :func:`simulate`,
    :func:`monte_carlo` and :mod:`gnc_sym.sweep`.

    With GCC or Clang a step of at most :data:`INLINE_LIMIT` SX instructions is inlined into
    each loop (``flatten``), every input pointer the step reads is non-null (an input not given
    points at zeros: CasADi's meaning of a null input) and the compiler is told so, so CasADi's
    ``arg[i] ? ... : 0`` and ``res[i] != 0`` tests fold away, and the Monte Carlo loop that
    stores no output passes null output pointers, so the compiler may drop the work of the
    outputs nobody reads; a larger step (or an MX one) is inlined into one wrapper,
    ``<prefix>__step``, that the loops call. With GCC on x86-64 Linux that code (the loops, or the
    wrapper) is compiled twice (``target_clones``): for AVX (VEX encoding: three-operand
    instructions, 5-8 % fewer of them, and ``floor`` as one ``vroundsd`` instead of a sequence of
    conversions on the critical path of an ``ssa``) and for any x86-64; the loader picks the one
    the CPU runs. No FMA is formed (``-ffp-contract=off``) and ``floor`` is exact, so both give
    the same bits: the arithmetic of the step is untouched, the same operations in the same
    order. ``-DGNC_NO_TARGET_CLONES`` builds only the x86-64 version, ``-DGNC_PLAIN_DRIVER`` an
    ordinary call of the step (what the tests compare them with).
    """
    f = step.name()
    nx, nin, nout = step.nnz_in(0), step.n_in(), step.n_out()
    ny = sum(step.nnz_out(i) for i in range(nout))
    sz = [max(1, int(v)) for v in (step.sz_arg(), step.sz_res(), step.sz_iw(), step.sz_w())]
    offs, o = [], 0
    for i in range(nout):
        offs.append(o)
        o += step.nnz_out(i)
    nyb = max(1, ny - nx)
    nz = max([1] + [int(step.nnz_in(i)) for i in range(nin)])
    extra_in = ", ".join(f"const double* a{i}, long long s{i}" for i in range(1, 3))
    mc_in = ", ".join(f"const double* a{i}, long long s{i}, long long r{i}" for i in range(1, 3))
    set_args = "".join(f"    arg[{i}] = a{i} ? a{i} + k * s{i} : {prefix}_zeros;\n"
                       f"    GNC_NONNULL(arg[{i}]);\n" for i in range(1, nin))
    set_args_mc = "".join(f"        arg[{i}] = a{i} ? a{i} + j * r{i} + k * s{i} : "
                          f"{prefix}_zeros;\n        GNC_NONNULL(arg[{i}]);\n"
                          for i in range(1, nin))
    outs = [(i, step.nnz_out(i)) for i in range(1, nout) if step.nnz_out(i) > 0]
    set_res_traj = "".join(f"    res[{i}] = O[{i - 1}] + k * {n};\n    GNC_NONNULL(res[{i}]);\n"
                           for i, n in outs)
    if nx + sum(n for _, n in outs) <= SCAN_TERMS:   # one sum, written out
        sum_traj = " + ".join([f"xn[{i}]" for i in range(nx)]
                              + [f"res[{i}][{q}]" for i, n in outs for q in range(n)])
        sum_traj = f"    if (check && ({sum_traj}) * 0.0 != 0.0) {{\n"
    else:   # many values: the same sum in loops
        sum_traj = (f"    double sum = 0.0;\n    if (check) {{\n"
                    f"      for (i = 0; i < {nx}; ++i) sum += xn[i];\n"
                    + "".join(f"      for (i = 0; i < {n}; ++i) sum += res[{i}][i];\n"
                              for i, n in outs)
                    + "    }\n    if (check && sum * 0.0 != 0.0) {\n")
    find_out = "".join(f"        for (i = 0; i < {n}; ++i) if (res[{i}][i] * 0.0 != 0.0) "
                       f"{{ bad[0] = k; bad[1] = {i}; return 2; }}\n" for i, n in outs)
    # stored outputs: every further output into yb (its rows as in Y, less the state)
    set_res_out = "".join(f"        res[{i}] = yb + {offs[i] - nx};\n" for i in range(1, nout))
    set_res_none = "".join(f"        res[{i}] = 0;\n" for i in range(1, nout))
    call_out = ""
    if out is not None:   # metrics of the final state and the run's parameters (last input)
        if nin < 2:
            raise ValueError(f"{f}: metrics need a step (x, p) -> x_next")
        pi = nin - 1
        sz = [max(v, max(1, int(w))) for v, w in
              zip(sz, (out.sz_arg(), out.sz_res(), out.sz_iw(), out.sz_w()))]
        call_out = (f"    if (OUT && !rc) {{\n      for (i = 0; i < {sz[0]}; ++i) arg[i] = 0;\n"
                    f"      for (i = 0; i < {sz[1]}; ++i) res[i] = 0;\n      arg[0] = x;\n"
                    f"      arg[1] = a{pi} ? a{pi} + j * r{pi} : 0;\n"
                    f"      res[0] = OUT + j * {out.nnz_out(0)};\n"
                    f"      rc = {out.name()}(arg, res, iw, w, 0);\n    }}\n")

    small = step.is_a("SXFunction") and step.n_instructions() <= INLINE_LIMIT
    call = f if small else f"{prefix}__step"   # CasADi refuses "__" in names: no clash
    entry = "GNC_FLATTEN GNC_CLONES " if small else ""
    wrapper = "" if small else (
        f"/* {step.n_instructions()} instructions: one copy of the step per target, called from "
        f"the loops */\nstatic GNC_FLATTEN GNC_CLONES int {call}(const casadi_real** arg, "
        "casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {\n"
        f"  return {f}(arg, res, iw, w, mem);\n}}\n")

    def mc_loop(store: bool) -> str:
        """The N steps of run j: storing states/outputs (``store``) or only the final state."""
        body = (f"      for (k = 0; k < N; ++k) {{\n        double* t;\n        arg[0] = x;\n"
                f"        GNC_NONNULL(x);\n{set_args_mc}        res[0] = xn;\n"
                f"        GNC_NONNULL(xn);\n")
        if store:
            body += (f"{set_res_out}        if ({call}(arg, res, iw, w, 0)) {{ rc = 1; break; }}\n"
                     "        t = x; x = xn; xn = t;\n"
                     "        if (tr) for (q = 0; q < nrows; ++q) "
                     "tr[(k + 1) * nrows + q] = x[rows[q]];\n"
                     "        if (to) for (q = 0; q < norows; ++q) "
                     "to[k * norows + q] = yb[orows[q]];\n      }\n")
        else:
            body += (f"{set_res_none}        if ({call}(arg, res, iw, w, 0)) {{ rc = 1; break; }}\n"
                     "        t = x; x = xn; xn = t;\n      }\n")
        return body

    return f"""
/* ---- gnc_sym.simulate compile-once driver for {f} (N, x0, inputs, parameters at run time) ---- */
#ifdef _OPENMP
#include <omp.h>
#endif
#if defined(GNC_PLAIN_DRIVER) || !defined(__GNUC__)
/* -DGNC_PLAIN_DRIVER: an ordinary call of the step (what the tests compare the others with) */
#define GNC_FLATTEN
#define GNC_CLONES
#define GNC_NONNULL(p) ((void)0)
#elif !defined(__clang__) && defined(__x86_64__) && defined(__GLIBC__) \
    && !defined(GNC_NO_TARGET_CLONES)
/* the step compiled twice: for AVX (VEX encoding, floor in one vroundsd) and for any x86-64,
   the loader picking the one the CPU runs (an ifunc); the same bits either way */
#define GNC_FLATTEN __attribute__((flatten))
#define GNC_CLONES __attribute__((target_clones("avx", "default")))
#define GNC_NONNULL(p) do {{ if (!(p)) __builtin_unreachable(); }} while (0)
#else
/* the step inlined into each loop; a pointer the caller knows is non-null, told to the compiler */
#define GNC_FLATTEN __attribute__((flatten))
#define GNC_CLONES
#define GNC_NONNULL(p) do {{ if (!(p)) __builtin_unreachable(); }} while (0)
#endif
#define {prefix}_NX {nx}
#define {prefix}_NY {ny}
/* an input not given: zeros (what a null input means to CasADi) */
static const casadi_real {prefix}_zeros[{nz}] = {{0}};
{wrapper}
{entry}CASADI_SYMBOL_EXPORT int {prefix}_traj(long long N, {extra_in}, double* X,
                                       double* const* O, int check, long long* bad) {{
  const casadi_real* arg[{sz[0]}];
  casadi_real* res[{sz[1]}];
  casadi_int iw[{sz[2]}];
  casadi_real w[{sz[3]}];
  long long k;
  int i;
  double acc = 0.0;
  for (i = 0; i < {sz[0]}; ++i) arg[i] = 0;
  for (i = 0; i < {sz[1]}; ++i) res[i] = 0;
  (void)a2; (void)s2; (void)a1; (void)s1; (void)O;
  if (check) {{
    for (i = 0; i < {nx}; ++i) acc += X[i] * 0.0;
    if (acc != 0.0) {{ bad[0] = 0; bad[1] = 0; return 2; }}
  }}
  for (k = 0; k < N; ++k) {{
    double* xn = X + (k + 1) * {nx};
    arg[0] = X + k * {nx};
    GNC_NONNULL(arg[0]);
    res[0] = xn;
    GNC_NONNULL(xn);
{set_args}{set_res_traj}    if ({call}(arg, res, iw, w, 0)) {{ bad[0] = k; return 1; }}
{sum_traj}      /* a NaN/Inf, or finite values whose sum overflowed: look at them one by one;
         the outputs of step k come before state row k + 1 */
{find_out}      for (i = 0; i < {nx}; ++i) if (xn[i] * 0.0 != 0.0) {{ bad[0] = k + 1; bad[1] = 0; return 2; }}
    }}
  }}
  return 0;
}}

{entry}CASADI_SYMBOL_EXPORT int {prefix}_mc(long long M, long long N, const double* X0,
                                     long long x0_stride, {mc_in}, double* XF,
                                     long long nrows, const long long* rows, double* TR,
                                     long long norows, const long long* orows, double* TO,
                                     double* OUT, int* FLAG, int threads) {{
  long long j;
  int fail = 0;
  (void)a2; (void)s2; (void)r2; (void)a1; (void)s1; (void)r1; (void)OUT; (void)threads;
#pragma omp parallel for schedule(static) num_threads(threads > 0 ? threads : omp_get_max_threads()) reduction(|:fail)
  for (j = 0; j < M; ++j) {{
    /* this thread's own work arrays and state buffers, on its stack */
    const casadi_real* arg[{sz[0]}];
    casadi_real* res[{sz[1]}];
    casadi_int iw[{sz[2]}];
    casadi_real w[{sz[3]}];
    double xa[{nx}], xb[{nx}], yb[{nyb}];
    double* x = xa;
    double* xn = xb;
    double* tr = TR ? TR + j * (N + 1) * nrows : 0;
    double* to = TO ? TO + j * N * norows : 0;
    long long k, q;
    int i, rc = 0;
    for (i = 0; i < {sz[0]}; ++i) arg[i] = 0;
    for (i = 0; i < {sz[1]}; ++i) res[i] = 0;
    for (i = 0; i < {nx}; ++i) x[i] = X0[j * x0_stride + i];
    if (tr) for (q = 0; q < nrows; ++q) tr[q] = x[rows[q]];
    if (tr || to) {{
{mc_loop(True)}    }} else {{   /* only the final state: the outputs' work is dead code */
{mc_loop(False)}    }}
    if (XF) for (i = 0; i < {nx}; ++i) XF[j * {nx} + i] = x[i];
{call_out}    if (FLAG) FLAG[j] = rc;
    fail |= rc != 0;
  }}
  return fail;
}}
"""


def bind_mc(lib: ctypes.CDLL, prefix: str):
    """The ``<prefix>_mc`` entry of a library built with the driver of :func:`_driver_source`,
    its ctypes signature set (used by :class:`CompiledRun` and by :mod:`gnc_sym.sweep`, whose
    workers load the same driver from the C text of an artefact)."""
    ll, P = ctypes.c_longlong, ctypes.POINTER(ctypes.c_double)
    fn = getattr(lib, f"{prefix}_mc")
    fn.restype = ctypes.c_int
    fn.argtypes = [ll, ll, P, ll, P, ll, ll, P, ll, ll, P, ll, ctypes.POINTER(ll), P, ll,
                   ctypes.POINTER(ll), P, P, ctypes.POINTER(ctypes.c_int), ctypes.c_int]
    fn._gnc_lib = lib   # keep the library loaded while the function lives
    return fn


class CompiledRun:
    """A step compiled once with a C driver loop: N, x0, inputs and parameters are run-time values.

    Built by :func:`compile_run`; :meth:`trajectory` and :meth:`mc` call the driver through
    ctypes on the numpy arrays they return (no copy of the trajectory, no CasADi call per step). One library per step
    structure, cached on disk by :func:`gnc_sym.codegen.build_library`: another N, x0 or
    parameter vector never generates or compiles again.
    """

    def __init__(self, step: ca.Function, lib: Path, prefix: str, openmp: bool):
        self.step, self.library, self.openmp = step, Path(lib), openmp
        self._lib = ctypes.CDLL(str(lib))
        ll, P = ctypes.c_longlong, ctypes.POINTER(ctypes.c_double)
        self._traj = getattr(self._lib, f"{prefix}_traj")
        self._traj.restype = ctypes.c_int
        self._traj.argtypes = [ll, P, ll, P, ll, P, ctypes.POINTER(P), ctypes.c_int,
                               ctypes.POINTER(ll)]
        self._mc = bind_mc(self._lib, prefix)
        self.nx = step.nnz_in(0)
        self.ny = sum(step.nnz_out(i) for i in range(step.n_out()))

    @staticmethod
    def _ptr(a):
        return None if a is None else a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    def _inputs(self, arrays):
        """[(array or None, step stride, run stride)] for inputs 1 and 2 (missing ones zero)."""
        out = []
        for i in (1, 2):
            a, s, r = arrays[i - 1] if i - 1 < len(arrays) else (None, 0, 0)
            if a is not None:
                a = np.ascontiguousarray(a, dtype=float)
                if a.size == 0:
                    a = None
            out.append((a, s, r))
        return out

    def trajectory(self, N: int, x0, inputs=(), check_finite: bool = True) -> tuple:
        """Run N steps into the result arrays: ``(X, outputs, bad)``.

        ``X`` has shape (N+1, nx) (row 0 is ``x0``, row k the state after k steps) and
        ``outputs[i-1]`` shape (N, nnz_i) (row k: further output i of step k); the driver writes
        them in place, nothing is stacked or copied afterwards. ``inputs`` = [(array, stride)]
        for step inputs 1 and 2. ``bad`` is ``None``, or, with ``check_finite``, where the run
        stopped at the first NaN/Inf: ``(k, 0)`` for state row k, ``(k, i)`` for output i of
        step k (rows after it are not computed).
        """
        X = np.empty((N + 1, self.nx))
        X[0] = np.asarray(x0, dtype=float).reshape(-1)
        step = self.step
        outs = [np.empty((N, step.nnz_out(i))) for i in range(1, step.n_out())]
        P = ctypes.POINTER(ctypes.c_double)
        optr = (P * max(1, len(outs)))(*[self._ptr(o) for o in outs])
        bad = (ctypes.c_longlong * 2)(0, 0)
        (a1, s1, _), (a2, s2, _) = self._inputs([(a, s, 0) for a, s in inputs])
        rc = self._traj(N, self._ptr(a1), s1, self._ptr(a2), s2, self._ptr(X), optr,
                        int(bool(check_finite)), bad)
        if rc == 1:
            raise SimulationError(f"{step.name()} failed in step {bad[0]}")
        return X, outs, ((int(bad[0]), int(bad[1])) if rc == 2 else None)

    def run(self, N: int, x0, inputs=()) -> np.ndarray:
        """Y of shape (N, ny): row k = :math:`[x_{k+1}, y_k]` (the outputs of step k); ``inputs`` =
        [(array, stride)].

        The layout of :func:`_sim_function` (the VM's), stacked from :meth:`trajectory` (a copy;
        :meth:`trajectory` is what :func:`simulate` calls). No NaN/Inf check.
        """
        X, outs, _ = self.trajectory(N, x0, inputs, check_finite=False)
        return np.hstack([X[1:], *outs]) if outs else X[1:].copy()

    def mc(self, M: int, N: int, X0, inputs=(), rows=(), out_rows=(), threads: int = 0) -> tuple:
        """(XF (M, nx), TR (M, N+1, len(rows)) or None, TO (M, N, len(out_rows)) or None).

        ``inputs`` = [(array, step stride, run stride)]; ``rows`` the state indices stored at
        every step; ``out_rows`` the indices (into the stacked further outputs) stored per step;
        ``threads`` the OpenMP threads (0: OpenMP's default; a library built without OpenMP
        runs serially whatever it is).
        """
        X0 = np.ascontiguousarray(X0, dtype=float)
        XF = np.empty((M, self.nx))
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        orows = np.ascontiguousarray(out_rows, dtype=np.int64)
        TR = np.empty((M, N + 1, len(rows))) if len(rows) else None
        TO = np.empty((M, N, len(orows))) if len(orows) else None
        (a1, s1, r1), (a2, s2, r2) = self._inputs(list(inputs))
        LP = ctypes.POINTER(ctypes.c_longlong)
        rc = self._mc(M, N, self._ptr(X0), self.nx, self._ptr(a1), s1, r1, self._ptr(a2), s2,
                      r2, self._ptr(XF), len(rows),
                      rows.ctypes.data_as(LP) if len(rows) else None, self._ptr(TR), len(orows),
                      orows.ctypes.data_as(LP) if len(orows) else None, self._ptr(TO), None,
                      None, int(threads))
        if rc:
            raise SimulationError(f"{self.step.name()} failed in a Monte Carlo run")
        return XF, TR, TO


def compile_run(step: ca.Function, openmp: bool = False) -> CompiledRun | None:
    """Compile ``step`` once with the generic C driver of :class:`CompiledRun` (cached).

    .. math:: x_{k+1} = \\mathrm{step}(x_k, u_k, p), \\qquad k = 0, \\dots, N-1

    with N, x_0, the per-step inputs u_k and the parameters p given at run time. Returns ``None``
    when no C compiler is available (callers fall back to the CasADi VM).
    """
    key = ("run", hash(step), openmp)
    hit = _RUN_CACHE.get(key)
    if hit is not None:
        codegen.note_reuse("c")   # built in this process: counts as a cache hit
        return hit[1]
    dense = _dense_step(step)
    prefix = f"gnc_{dense.name()}"
    lib = codegen.build_library([dense], name=prefix, openmp=openmp,
                                extra_source=_driver_source(dense, prefix),
                                symbols=[f"{prefix}_traj", f"{prefix}_mc"])
    if lib is None:   # no compiler or no usable library: warned once, the VM runs
        return None
    run = CompiledRun(dense, lib, prefix, openmp)
    _cached(key, lambda: (step, run))
    return run



# --------------------------------------------------------------------------------------------
# Named steps: a model (or a composed loop) as a discrete-time step that keeps its names
# --------------------------------------------------------------------------------------------

@dataclasses.dataclass
class Step:
    """A discrete-time step of a model with named ports: ``function(x, u, p) -> (x_next, y)``.

    Built by :func:`model_step` (``Model.step(h)``). It carries the names, units and domains of
    its states, inputs, parameters and outputs, so that :func:`simulate` takes every value by
    name and returns results by name. ``function`` is a plain CasADi Function (generate, map or
    fold it like any other).

    Attributes
    ----------
    function : casadi.Function
        ``(x, u, p) -> (x_next, y)``; ``y`` stacks the outputs at the start of the step.
    model : gnc_sym.model.Model
        The model it was built from (names, units, domains, defaults).
    h : float
        Step length (s).
    output_names : list of str
        Names of the rows of ``y``.
    hold : tuple of str
        Internal signals held over the step (sampled, zero-order hold).
    """

    function: ca.Function
    model: object
    h: float
    output_names: list
    hold: tuple = ()

    state_names = property(lambda self: self.model.state_names)
    input_names = property(lambda self: self.model.input_names)
    param_names = property(lambda self: self.model.param_names)

    def autonomous(self) -> ca.Function:
        """``(x, p) -> (x_next, y)``: the step of a model without inputs, for the engines that
        take an (x, p) step (:func:`monte_carlo`, :mod:`gnc_sym.sweep`, ``fold``)."""
        if self.input_names:
            from .errors import ModelError
            raise ModelError(f"step of '{self.model.name}' has inputs {self.input_names}; only a "
                             "model without inputs is autonomous")
        if getattr(self, "_xp", None) is None:
            fn = self.function
            xs, ps = ca.SX.sym("x", fn.sparsity_in(0)), ca.SX.sym("p", fn.sparsity_in(2))
            self._xp = ca.Function(fn.name() + "_xp", [xs, ps],
                                   fn.call([xs, ca.SX(0, 1), ps]), ["x", "p"], ["x_next", "y"])
        return self._xp

    def param_vector(self, params=None) -> np.ndarray:
        """Parameters by name (defaults for the others, domains checked) as the vector ``p``."""
        return self.model.param_values(params)

    def __call__(self, x, u=None, params=None) -> dict:
        """One step numerically: ``{"x_next": {name: value}, <output>: value, ...}``."""
        xv = self.model.state_vector(x)
        uv = self.model.input_vector(u, missing="zero" if u is None else "error")
        xn, y = self.function(xv, uv, self.param_vector(params))
        xn, y = np.array(xn).ravel(), np.array(y).ravel()
        out = {"x_next": dict(zip(self.state_names, xn.tolist()))}
        out.update(zip(self.output_names, y.tolist()))
        return out


def model_step(model, h, hold=(), name=None) -> Step:
    """One RK4 step of a model with its discrete update first and chosen signals held.

    .. math::
        x_k^+ = g(x_k, u_k, p), \\qquad s_k = s(x_k^+, u_k, p)\\ (\\text{held signals}),
        \\qquad y_k = h(x_k^+, u_k, s_k, p),

        x_{k+1} = \\mathrm{RK4}_h\\big(f(\\cdot, u_k, s_k, p),\\, x_k^+\\big)

    (Butcher 2016, sec. 23). ``g`` is the model's update (identity where none is given); a held
    signal (e.g. the rudder command ``delta`` of a composed loop) is evaluated once at the start
    of the step and held over it, as a zero-order-hold sampled controller (Fossen 2021, §12
    simulation loops); every other signal is evaluated inside each RK4 stage.

    Parameters
    ----------
    model : gnc_sym.model.Model
    h : float
        Step length (s), > 0.
    hold : sequence of str
        Names of internal signals (``model.signals``) to hold over the step.
    name : str, optional
        Name of the Function (default ``<model>_step``).

    Returns
    -------
    Step
    """
    from .errors import ModelError

    h = _check_h(h)
    hold = tuple(hold)
    for s in hold:
        if s not in model.signals:
            raise ModelError(f"model '{model.name}': cannot hold '{s}': it is not an internal "
                             f"signal (signals: {', '.join(model.signals) or 'none'})")
    x, u, p = model.x, model.u, model.p
    S = ca.vertcat(*[model.signals[s][0] for s in hold]) if hold else ca.SX(0, 1)
    missing = [n for n in model.state_names if n not in model._f]
    if missing:   # before the dynamics are read (a bare KeyError otherwise)
        raise ModelError(f"model '{model.name}': no dynamics for states {missing}")
    f_keep = model.resolve(ca.vertcat(*[model._f[n] for n in model.state_names]), keep=hold) \
        if model.states else ca.SX(0, 1)
    # the held signals and the outputs at the start of the step, from one evaluation at x⁺ (one
    # call: their common subexpressions, e.g. the guidance inside the rudder command, are
    # computed once); an output equal to a held signal is that same value
    raw = [model.signals[s][1] for s in hold] + list(model.outputs.values())
    both = model.resolve(ca.vertcat(*raw)) if raw else ca.SX(0, 1)   # one substitution: shared
    s_def, y_full = both[:len(hold)], both[len(hold):]
    if model.updates:
        x_plus = ca.vertcat(*[model.resolve(model.updates[n]) if n in model.updates
                              else model.sym(n) for n in model.state_names])
    else:
        x_plus = x
    F = ca.Function("f_held", [x, u, p, S], [f_keep])
    G = ca.Function("held_and_outputs", [x, u, p], [s_def, y_full])
    s_k, y_k = G(x_plus, u, p)
    x_next = rk4(lambda xx: F(xx, u, p, s_k), x_plus, h)
    fn = ca.Function(name or f"{model.name}_step", [x, u, p], [x_next, y_k],
                     ["x", "u", "p"], ["x_next", "y"])
    return Step(function=fn, model=model, h=h, output_names=list(model.outputs), hold=hold)


def _named_inputs(step: Step, inputs, N) -> np.ndarray:
    """Per-step inputs by name ({name: array of N values}) or an (N, nu) array -> (N, nu)."""
    names = step.input_names
    nu = len(names)
    if inputs is None:
        if nu:
            raise ParameterError("inputs", f"required: the step has inputs {names} (give a dict "
                                 "name -> array of N values)")
        return np.zeros((N, 0))
    if isinstance(inputs, dict):
        unknown = [k for k in inputs if k not in names]
        if unknown:
            raise ParameterError("inputs", f"'{unknown[0]}' is not an input (inputs: "
                                 f"{', '.join(names) or 'none'})")
        cols = []
        for n in names:
            if n not in inputs:
                raise ParameterError("inputs", f"no values for input '{n}'")
            a = np.asarray(inputs[n], dtype=float)
            if a.shape != (N,):
                raise ParameterError("inputs", f"input '{n}' needs {N} values (one per step), "
                                     f"got shape {a.shape}")
            cols.append(a)
        return np.column_stack(cols) if cols else np.zeros((N, 0))
    a = np.asarray(inputs, dtype=float)
    if a.shape != (N, nu):
        raise ParameterError("inputs", f"must have shape ({N}, {nu}) (columns {names}) or be a "
                             "dict by name", a.shape)
    return a


def _simulate_named(step: Step, x0, N, params, inputs, backend, fill=None) -> "SimResult":
    m = step.model
    xv = m.state_vector(x0, fill=fill)
    pv = step.param_vector(params)
    U = _named_inputs(step, inputs, N)
    res = simulate(step.function, xv, N, params=pv, inputs=U if U.shape[1] else None,
                   backend=backend, state_names=m.state_names, h=step.h)
    Y = res.outputs.pop("y", None)
    if Y is not None and step.output_names:
        Y = np.asarray(Y).reshape(N, -1)
        for i, n in enumerate(step.output_names):
            res.outputs[n] = Y[:, i]   # a column of the array the driver wrote
    for i, n in enumerate(step.input_names):
        res.outputs.setdefault(n, U[:, i].copy())
    res.params = dict(zip(step.param_names, pv.tolist()))
    res.units = {v.name: v.unit for v in m.states + m.inputs if v.unit}
    res.units.update({n: u for n, u in m.output_units.items() if u})
    return res


def simulate(step, x0, N: int, params=None, inputs=None, backend: str = "c",
             state_names=None, h: float | None = None, dt: float | None = None,
             fill: float | None = None) -> SimResult:
    """Run ``N`` steps of ``step`` in one call of a compiled run Function.

    .. math::
        x_{k+1} = \\mathrm{step}(x_k, u_k, p), \\qquad k = 0, \\dots, N-1

    run as generated C by the compile-once driver of :func:`compile_run` (the results written
    in place, NaN/Inf found as they are written), or on the CasADi VM as a tower of blocks (the
    semantics of ``step.mapaccum(N)``; see :func:`_sim_function`); no Python loop either way. With ``step`` from :func:`rk4_step` this is the classical RK4 integration
    (Butcher 2016, sec. 23).

    Parameters
    ----------
    step : Step or casadi.Function
        A named :class:`Step` (``Model.step(h)``): then ``x0`` and ``inputs`` go by name, ``params``
        is a dict of overrides of the model's defaults (domains checked), and the result carries
        every state, input and output by name. Or a bare Function ``(x) -> x_next``,
        ``(x, u) -> x_next``, ``(x, p) -> x_next`` or ``(x, u, p) -> x_next``; further outputs are
        stored per step. With two inputs the second one receives ``inputs`` if given, else
        ``params``.
    x0 : dict or array_like, shape (nx,)
        Initial state (by name for a Step; a full-length vector otherwise; never broadcast).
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
    h : float, optional
        Step length (s), for ``SimResult.t``; step indices when omitted (``dt`` is the old
        spelling). A Step knows its own h.
    fill : float, optional
        For a Step: the value of the states ``x0`` leaves out, given explicitly (``fill=0``);
        without it a missing state is refused by name (the rule of
        :meth:`gnc_sym.model.Model.linearise` too).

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
    fn = _check_step(step)
    check_steps(N, run_bytes_per_step(fn), name="N")
    if isinstance(step, Step):
        return _simulate_named(step, x0, N, params, inputs, backend, fill)
    if fill is not None:
        raise ParameterError("fill", "applies to a named Step's x0 by name; a bare Function "
                             "takes a full x0")
    if h is not None and dt is not None:
        raise ParameterError("h", "give h= (the step length), not both h= and dt=")
    dt = h if h is not None else dt
    if dt is not None:
        dt = _check_h(dt)
    names = _state_names(step, state_names)
    u_idx, p_idx = _roles(step, inputs is not None, params is not None)
    if not step.sparsity_in(0).is_dense():
        raise ValueError(f"state input {step.name_in(0)!r} must be dense")
    nx = step.nnz_in(0)
    x0 = _column(x0, nx, "x0")
    args = [x0]
    if u_idx is not None:
        args.append(_per_step(inputs, step, u_idx, N) if inputs is not None
                    else np.zeros((step.size1_in(u_idx), N)))
    if p_idx is not None:
        args.append(_column(params, step.nnz_in(p_idx), "params") if params is not None
                    else np.zeros(0))
    run = compile_run(step) if backend == "c" else None
    t = None   # SimResult.t is made on first use; an error message makes its own
    if run is not None:  # compiled once per step: N, x0, inputs and parameters at run time
        per = {}
        if u_idx is not None:
            per[u_idx] = (np.ascontiguousarray(args[1].T), step.nnz_in(u_idx))
        if p_idx is not None:
            per[p_idx] = (_dense_entries(step, p_idx, args[-1]), 0)
        # the driver writes x and every output into the arrays returned and stops at the first
        # NaN/Inf it meets (the scan is fused into the loop)
        x, flat, bad = run.trajectory(N, x0, [per.get(i, (None, 0)) for i in (1, 2)])
        if bad is not None:
            k, i = bad
            t = _times(x.shape[0], dt)
            if i:
                _nonfinite_output(step.name_out(i), k, t, dt)
            _nonfinite_state(x, k, t, names, dt)
        used = "c"
    else:
        key = ("sim", hash(step), N, u_idx, p_idx)
        _, fn, _u = _cached(key, lambda: (step, *_build_sim(step, N, u_idx, p_idx)))
        Y = _evaluate(fn, args)  # (N, ny): row k = [x_{k+1}, vec(y_k), ...]
        used = "vm"
        x = np.vstack([x0[None, :], Y[:, :nx]])
        flat, off = [], nx
        for i in range(1, step.n_out()):
            n = step.numel_out(i)   # densified
            flat.append(Y[:, off:off + n])
            off += n
    outputs = {}
    for i, arr in zip(range(1, step.n_out()), flat):
        r, c = step.size_out(i)
        if c == 1:
            arr = arr.reshape(N) if r == 1 else arr   # views: nothing copied
        else:   # (N, r, c) from column-major rows
            arr = np.ascontiguousarray(arr.reshape(N, c, r).transpose(0, 2, 1))
        outputs[step.name_out(i)] = arr
    if run is None:
        _first_nonfinite(x, _times(x.shape[0], dt), names, outputs, dt)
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
    zp = ca.vec(z[nx:])   # vec: an empty slice of a 1-by-1 z is 1-by-0, not 0-by-1
    p = ca.reshape(zp, step.size_in(1))
    x_next = step.call([x, p])[0]
    unit = ca.Function(f"{step.name()}_z1", [z], [ca.vertcat(ca.vec(x_next), zp)])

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


def _build_mc(step, N, M, rows, par):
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
    return _on_vm(mc_named)


def monte_carlo(step: ca.Function, x0, N: int, params, openmp: bool = True,
                backend: str = "c", store=None, state_names=None,
                check_finite: bool = True, inputs=None, store_outputs=None) -> MonteCarloResult:
    """Run ``M`` independent simulations of ``N`` steps, one per row of ``params``.

    .. math::
        x^{(j)}_{k+1} = \\mathrm{step}\\big(x^{(j)}_k[, u_k^{(j)}], p^{(j)}\\big), \\qquad
        j = 1, \\dots, M, \\quad k = 0, \\dots, N-1

    As generated C (``backend="c"``) the step is compiled once with the driver of
    :func:`compile_run` (M, N, the initial states, inputs and parameters are run-time values; the
    M runs are an ``#pragma omp parallel for`` when ``openmp``); on the CasADi VM it is
    ``step.fold(N).map(M)`` (CasADi user guide, "map, mapaccum and fold").

    Parameters
    ----------
    step : casadi.Function
        ``(x, p) -> x_next`` (e.g. from :func:`closed_loop_step`), or ``(x, u, p) -> x_next`` with
        per-step ``inputs``.
    x0 : array_like, shape (nx,) or (M, nx)
        Initial state shared by every run, or one per run.
    N : int
        Steps per run.
    params : array_like, shape (M, np), or dict
        One parameter vector per run; for a named :class:`Step` a dict ``{name: value or array of
        M values}`` (the others at their defaults, every value checked against its domain).
    openmp : bool
        Runs in parallel (OpenMP, default) or one after the other.
    backend : {"c", "vm"}
        Generated C (default) or the CasADi VM.
    store : sequence of str, optional
        State names whose whole trajectories are kept (memory M*(N+1) doubles each).
    state_names : sequence of str, optional
        Names of the states.
    check_finite : bool
        Raise :class:`SimulationError` when a final state is NaN/Inf (naming the run).
    inputs : array_like, shape (N, nu) or (M, N, nu), optional
        Per-step inputs of a ``(x, u, p)`` (or ``(x, u)``, then ``params=None``) step: shared by
        every run, or one sequence per run.
    store_outputs : sequence of str, optional
        Further outputs of the step (by their Function output names) kept at every step, as
        ``MonteCarloResult.outputs[name]`` of shape (M, N) or (M, N, size) (generated C only);
        the size entries are the output's, dense, column by column (a sparse output's zeros
        included, as :func:`simulate` gives them).

    Returns
    -------
    MonteCarloResult
    """
    N = _check_n(N)
    backend = _check_backend(backend)
    if isinstance(step, Step):
        return _monte_carlo_named(step, x0, N, params, openmp, backend, store, check_finite,
                                  inputs)
    names = _state_names(step, state_names)
    if step.n_in() not in (2, 3):
        raise ValueError(f"{step.name()} must take (x, p), (x, u) or (x, u, p) for monte_carlo, "
                         f"has {step.n_in()} inputs")
    if step.n_in() == 2 and params is None and inputs is not None:
        u_idx, p_idx = 1, None
    else:
        p_idx = step.n_in() - 1
        u_idx = 1 if step.n_in() == 3 else None
    if u_idx is not None and inputs is None and step.nnz_in(1) > 0:
        raise ParameterError("inputs", f"required by {step.name()} (input {step.name_in(1)!r})")
    if u_idx is None and inputs is not None:
        raise ParameterError("inputs", f"{step.name()} takes no per-step input")
    for i in range(step.n_in()):   # the C driver and the VM fold index dense columns
        if not step.sparsity_in(i).is_dense():
            sp = step.sparsity_in(i)
            raise ValueError(f"input {step.name_in(i)!r} of {step.name()} must be dense for "
                             f"monte_carlo ({sp.size1()}-by-{sp.size2()} with {sp.nnz()} "
                             "nonzeros); simulate takes sparse parameters")
    nx = step.nnz_in(0)
    if p_idx is None:
        X0a = np.asarray(x0, dtype=float)
        Ua = np.asarray(inputs, dtype=float)
        M = X0a.shape[0] if X0a.ndim == 2 else (Ua.shape[0] if Ua.ndim == 3 else 1)
        P = np.zeros((M, 0))
    else:
        n_p = step.nnz_in(p_idx)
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
    U = None
    if u_idx is not None:
        nu = step.nnz_in(1)
        U = np.zeros((N, nu)) if inputs is None else np.asarray(inputs, dtype=float)
        if U.ndim == 1 and nu == 1:
            U = U[:, None]
        if U.shape not in ((N, nu), (M, N, nu)):
            raise ParameterError("inputs", f"must have shape ({N}, {nu}) or ({M}, {N}, {nu})",
                                 U.shape)
    store = list(store or [])
    for s in store:
        if s not in names:
            raise ParameterError("store", f"unknown state (states: {', '.join(names)})", s)
    rows = [names.index(s) for s in store]
    store_outputs = list(store_outputs or [])
    out_names = [step.name_out(i) for i in range(1, step.n_out())]
    out_rows, out_slices, off = [], {}, 0
    offsets = {}
    for i in range(1, step.n_out()):   # the driver's layout: the dense step's (_dense_step)
        offsets[step.name_out(i)] = (off, step.numel_out(i))
        off += step.numel_out(i)
    for o in store_outputs:
        if o not in offsets:
            raise ParameterError("store_outputs", f"unknown output (outputs: "
                                 f"{', '.join(out_names) or 'none'})", o)
        a, n = offsets[o]
        out_slices[o] = slice(len(out_rows), len(out_rows) + n)
        out_rows += list(range(a, a + n))

    par = "openmp" if openmp else "serial"
    run = compile_run(step, openmp=openmp) if backend == "c" else None
    outputs = {}
    if run is not None:
        per = [(None, 0, 0), (None, 0, 0)]
        if u_idx is not None:
            nu = step.nnz_in(1)
            per[0] = (U, nu, N * nu if U.ndim == 3 else 0)
        if p_idx is not None:
            per[p_idx - 1] = (P, 0, n_p)
        final, TR, TO = run.mc(M, N, X0, per, rows, out_rows)
        traj = {s: TR[:, :, i].copy() for i, s in enumerate(store)} if rows else {}
        for o, sl in out_slices.items():
            if sl.stop - sl.start == 1:   # one value per step: (M, N)
                outputs[o] = TO[:, :, sl.start].copy()
            else:   # (M, N, size); an output without entries is (M, N, 0), stored or not
                outputs[o] = TO[:, :, sl].copy() if TO is not None else np.empty((M, N, 0))
        used = "c"
    else:
        if u_idx is not None or store_outputs or p_idx is None:
            raise ParameterError("backend", "per-step inputs and stored outputs in monte_carlo "
                                 "need the generated C backend (a C compiler)")
        key = ("mc", hash(step), N, M, tuple(rows), par)
        _, fn, _u = _cached(key, lambda: (step, *_build_mc(step, N, M, rows, par)))
        res = fn.call([ca.DM(X0.T), ca.DM(P.T)])
        final = np.asarray(res[0]).T.copy()
        traj = {}
        if rows:
            T = np.asarray(res[1]).reshape(N + 1, len(rows), M, order="F")  # (N+1, k, M)
            traj = {s: T[:, i, :].T.copy() for i, s in enumerate(store)}
        used = "vm"
    if check_finite:
        bad = ~np.all(np.isfinite(final), axis=1)
        if bad.any():
            j = int(np.argmax(bad))
            states = [names[i] for i in np.flatnonzero(~np.isfinite(final[j]))]
            raise SimulationError(f"Monte Carlo run {j} (of {M}) ended with NaN/Inf in state(s) "
                                  f"{', '.join(states)}; rerun it with simulate() to find the step")
    return MonteCarloResult(final=final, names=names, trajectories=traj, backend=used,
                            parallel=par, outputs=outputs)


def _runs_by_name(variables, values, what, owner, check):
    """{name: scalar or (M,) array} -> (M, n) matrix, the others at their defaults; M >= 1."""
    from .errors import ModelError

    values = dict(values or {})
    names = [v.name for v in variables]
    for k in values:
        if k not in names:
            raise ModelError(f"model '{owner}': '{k}' is not a {what} (its {what}s: "
                             f"{', '.join(names) or 'none'})")
    sizes = {k: np.size(v) for k, v in values.items() if np.ndim(v) > 0}
    M = set(sizes.values())
    if len(M) > 1:
        raise ModelError(f"model '{owner}': per-run {what} arrays differ in length {sizes}")
    M = M.pop() if M else 1
    cols = []
    for v in variables:
        if v.name in values:
            # a scalar for every run, or M values in any shape (M counts them by np.size)
            col = np.broadcast_to(np.asarray(values[v.name], dtype=float).ravel(), (M,))
        elif check is not None and v.default is not None:
            col = np.full(M, v.default)
        else:
            raise ModelError(f"model '{owner}': no value for {what} '{v.name}'")
        if check is not None:
            for c in np.unique(col):
                check(v, c)   # the first value outside the domain is refused by name
        cols.append(np.asarray(col, dtype=float))
    return np.column_stack(cols) if cols else np.zeros((M, 0)), M


def _monte_carlo_named(step, x0, N, params, openmp, backend, store, check_finite, inputs):
    m = step.model
    P, M = _runs_by_name(m.params, params, "parameter", m.name, lambda v, a: v.check(a))
    if isinstance(x0, dict):
        X0, Mx = _runs_by_name(m.states, x0, "state", m.name, None)
    else:
        X0, Mx = m.state_vector(x0)[None, :], 1
    if Mx not in (1, M):
        if M == 1:
            P, M = np.tile(P, (Mx, 1)), Mx
        else:
            from .errors import ModelError
            raise ModelError(f"model '{m.name}': {Mx} initial states for {M} parameter sets")
    if X0.shape[0] == 1:
        X0 = np.tile(X0, (M, 1))
    U = None
    if m.inputs:
        if inputs is None:
            raise ParameterError("inputs", f"required: the step has inputs {m.input_names}")
        U = _named_inputs(step, inputs, N) if isinstance(inputs, dict) else np.asarray(inputs)
    fn = step.function if m.inputs else step.autonomous()  # (x, u, p) with an empty u: (x, p)
    res = monte_carlo(fn, X0, N, P, openmp=openmp, backend=backend, store=store,
                      state_names=m.state_names, check_finite=check_finite, inputs=U)
    res.params = {n: P[:, i].copy() for i, n in enumerate(m.param_names)}
    return res
