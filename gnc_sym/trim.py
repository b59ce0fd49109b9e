"""Trim (steady operating points) of any :class:`gnc_sym.model.Model`, by name.

A trim is a point :math:`(x^*, u^*)` at which chosen state derivatives take chosen values,

.. math::
    \\begin{aligned}
    f_i(x^*, u^*, p) &= \\dot x^*_i && \\text{for every } i \\text{ in residuals}
        \\quad (\\dot x^*_i = 0 \\text{ unless given in targets}), \\\\
    g_j(x^*, u^*, p) &= c_j && \\text{for every output } j \\text{ in outputs}
        \\quad (\\text{e.g. airspeed } V_a = 30 \\text{ m/s}),
    \\end{aligned}

solved for the ``free`` states and inputs while every other state and input is held at its value in
``fixed`` (zero when not named). Equations and unknowns are matched by count, so the problem is a
square root-finding problem, solved with CasADi's Newton ``rootfinder`` on the model's own
expressions (exact Jacobians) from one or more starting guesses. A trim that does not exist at
these parameters (Newton does not converge, or converges to a point whose residual is not small)
is refused with one line naming the model and the equations: :class:`gnc_sym.errors.DesignError`.

Examples: a ship in straight-line motion (ṙ = 0 for δ, ẏ_e = 0 for ψ); the wings-level, level
flight of a UAV at airspeed V_a ([BM12] §5.3: u̇ = ẇ = q̇ = ḣ = 0 and V_a = V_a* for u, w, θ, δ_e,
δ_t).

References
----------
[BM12] R. W. Beard & T. W. McLain, *Small Unmanned Aircraft*, Princeton 2012, §5.3 (trim).
[F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., 2021,
Ch. 7 (steady turning, straight-line motion).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .errors import DesignError, ParameterError

__all__ = ["TrimPoint", "trim"]


@dataclass
class TrimPoint:
    """A trim of a model: x*, u* (model order), the parameter values and the largest residual.

    ``x`` and ``u`` are full vectors in the model's state/input order; :meth:`as_dict` gives them by
    name. ``xdot`` is f(x*, u*, p) over all states (the states not in ``residuals`` may move, e.g.
    the position of a ship in straight-line motion).
    """

    model: str
    x: np.ndarray
    u: np.ndarray
    xdot: np.ndarray
    residual: float
    state_names: list = field(default_factory=list)
    input_names: list = field(default_factory=list)
    free: list = field(default_factory=list)

    def as_dict(self):
        """{"x": {name: value}, "u": {name: value}, "xdot": {...}, "residual", "free"}."""
        return {"x": dict(zip(self.state_names, self.x.tolist())),
                "u": dict(zip(self.input_names, self.u.tolist())),
                "xdot": dict(zip(self.state_names, self.xdot.tolist())),
                "residual": self.residual, "free": list(self.free)}


def _pvec(model, p):
    if p is None or isinstance(p, dict):
        return model.param_values(p)
    return np.asarray(p, float).ravel()


def trim(model, free, residuals=None, fixed=None, targets=None, outputs=None, guess=None, p=None,
         tol=1e-10, max_iter=100, guesses=None):
    """Solve f(x, u, p) = ẋ* (chosen rows) and y(x, u, p) = c for the ``free`` states/inputs.

    Equations: f_i(x, u, p) − ẋ*_i = 0 for i in ``residuals`` (state names; ẋ*_i from ``targets``,
    default 0) and y_j(x, u, p) − c_j = 0 for the model outputs j in ``outputs`` (dict name -> c_j).
    Unknowns: the ``free`` states and inputs; every other state and input is held at ``fixed``
    (dict name -> value, zero when not named). Newton's method (CasADi ``rootfinder``, exact
    Jacobians) from ``guess`` (dict name -> value for free variables; default their ``fixed``
    value or 0), then from each dict in ``guesses``, until one converges to a residual below
    ``tol · max(1, max|z|, max|fixed|)`` (max-norm; relative to the size of the point, as
    Newton's floor is the rounding of its terms: a trim at h = 1e6 m is accepted at 1e-10
    relative, not refused for a residual of 2e-10).

    Parameters
    ----------
    model : gnc_sym.model.Model
    free : list of str
        States and inputs to solve for.
    residuals : list of str, optional
        States whose derivative is prescribed; default all states.
    fixed, targets, outputs, guess : dict, optional
        As above (SI units, rad).
    p : dict or array, optional
        Parameter overrides (dict, checked against the domains) or a full parameter vector.
    tol : float
        Relative acceptance bound on the max-norm of the residual (see above), in (0, 1).
    max_iter : int
        Newton iterations per starting guess.
    guesses : list of dict, optional
        Further starting guesses, tried in order.

    Returns
    -------
    TrimPoint

    Raises
    ------
    ParameterError
        An unknown state/input/output name, a name both free and fixed, or a count of equations
        that differs from the count of unknowns (decided before any computation).
    DesignError
        No trim at these parameters: Newton did not converge from any starting guess.
    """
    xs, us = model.state_names, model.input_names
    names = xs + us
    free = list(free)
    residuals = list(xs if residuals is None else residuals)
    fixed, targets = dict(fixed or {}), dict(targets or {})
    outputs = dict(outputs or {})
    for n in free:
        if n not in names:
            raise ParameterError("free", f"'{n}' is not a state or input of model '{model.name}' "
                                         f"(known: {', '.join(names)})")
    for n in fixed:
        if n not in names:
            raise ParameterError(n, f"is not a state or input of model '{model.name}' "
                                    f"(known: {', '.join(names)})")
    for n in list(residuals) + list(targets):
        if n not in xs:
            raise ParameterError("residuals", f"'{n}' is not a state of model '{model.name}' "
                                              f"(known: {', '.join(xs)})")
    for n in outputs:
        if n not in model.output_names:
            raise ParameterError("outputs", f"'{n}' is not an output of model '{model.name}' "
                                            f"(known: {', '.join(model.output_names) or 'none'})")
    n_eq = len(residuals) + len(outputs)
    if n_eq != len(free) or len(set(free)) != len(free):
        raise ParameterError("free", f"a trim of model '{model.name}' needs as many distinct free "
                                     f"variables as equations: {len(free)} free ({', '.join(free)}) "
                                     f"for {n_eq} equations")
    for what, d in (("fixed", fixed), ("targets", targets), ("outputs", outputs),
                    ("guess", guess or {})):
        for n, v in d.items():
            try:
                ok = math.isfinite(float(v))
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ParameterError(n, f"trim {what} value must be a finite number", v)
    for gs in guesses or []:
        for n, v in dict(gs).items():
            if n not in names:
                raise ParameterError("guesses", f"'{n}' is not a state or input of model "
                                                f"'{model.name}'")
    if not (isinstance(tol, (int, float)) and 0 < tol < 1):
        raise ParameterError("tol", "must be a number in (0, 1)", tol)
    pv = _pvec(model, p)
    base = np.array([float(fixed.get(n, 0.0)) for n in names])
    fi = [names.index(n) for n in free]
    z = ca.SX.sym("z", len(free))
    w = ca.SX(ca.DM(base))
    for k, i in enumerate(fi):
        w[i] = z[k]
    x, u = w[:len(xs)], w[len(xs):]
    xd = model.f(x, u, pv)
    eqs = [xd[xs.index(n)] - float(targets.get(n, 0.0)) for n in residuals]
    if outputs:
        y = model.h(x, u, pv)
        on = model.output_names
        eqs += [y[on.index(n)] - float(c) for n, c in outputs.items()]
    g = ca.Function("trim_residual", [z], [ca.vertcat(*eqs)])
    rf = ca.rootfinder("trim", "newton", g, {"error_on_fail": False, "max_iter": int(max_iter),
                                              "abstol": min(tol, 1e-12) * 1e-2})
    starts = [dict(guess or {})] + [dict(gs) for gs in (guesses or [])]
    best = None
    for st in starts:
        z0 = np.array([float(st.get(n, fixed.get(n, 0.0))) for n in free])
        try:
            sol = np.array(rf(ca.DM(z0))).ravel()
        except RuntimeError:
            continue
        if not np.all(np.isfinite(sol)):
            continue
        res = float(np.abs(np.array(g(sol))).max()) if n_eq else 0.0
        if not np.isfinite(res):   # a NaN residual (e.g. sqrt of a negative start) is no trim
            continue
        # relative acceptance: Newton's floor is rounding of the terms, ~ eps |z|
        bound = tol * max(1.0, float(np.abs(sol).max(initial=0.0)),
                          float(np.abs(base).max(initial=0.0)))
        if best is None or res < best[1]:
            best = (sol, res, bound)
        if res < bound:
            break
    if best is None or best[1] >= best[2]:
        what = ", ".join([f"d{n}/dt = {targets.get(n, 0.0):g}" for n in residuals]
                         + [f"{n} = {c:g}" for n, c in outputs.items()])
        got = "" if best is None else f" (best residual {best[1]:.3g})"
        raise DesignError(f"no trim of model '{model.name}' with {what} for "
                          f"{', '.join(free)} at these parameters: the Newton iteration did not "
                          f"converge{got}")
    full = base.copy()
    full[fi] = best[0]
    xv, uv = full[:len(xs)], full[len(xs):]
    xdot = np.array(model.f(xv, uv, pv)).ravel()
    return TrimPoint(model.name, xv, uv, xdot, best[1], list(xs), list(us), free)
