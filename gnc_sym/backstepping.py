"""Integrator backstepping: time derivatives along the dynamics, virtual controls, V̇ checks.

The derivative of a stabilising function along the dynamics ẋ = f(x) is the Lie derivative
``α̇ = (∂α/∂x) f(x)``, computed exactly with one forward-mode sweep, ``casadi.jtimes(alpha, x, f)``;
the SymPy view of it comes from :func:`gnc_sym.symbolic.to_sympy`. The backstepping step itself
(choose α so that ż = −k z − coupling) and the Lyapunov check (V̇ = target) are done in SymPy,
where the result is read by a student.

References
----------
- [F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley
  2021, Ch. 16 (integrator backstepping, Lyapunov design).
- H. K. Khalil, *Nonlinear Systems*, 3rd ed., Prentice Hall 2002, §14.3 (backstepping).
- CasADi 3.8 API, ``casadi.jtimes``.
"""
from __future__ import annotations

import numpy as np
import casadi as ca
import sympy

from gnc_sym.errors import DesignError
from gnc_sym.symbolic import to_sympy

__all__ = ["lie_derivative", "time_derivative", "lyapunov_derivative",
           "integrator_backstepping_step", "check_identity", "vdot_check"]


def _casadi_args(alpha, x, f):
    if not isinstance(x, (ca.SX, ca.MX)) or not x.is_symbolic():
        raise TypeError("x must be a CasADi symbolic vector (SX.sym / MX.sym or vertcat of symbols)")
    f = ca.vertcat(*f) if isinstance(f, (list, tuple)) else f
    if isinstance(x, ca.SX):
        alpha, f = ca.SX(alpha), ca.SX(f)
    if not x.is_column():
        raise ValueError(f"x must be a column vector, got shape {x.shape}")
    if f.shape != x.shape:
        raise ValueError(f"f must have the shape of x {x.shape}, got {f.shape}")
    return alpha, x, f


def lie_derivative(alpha, x, f):
    """Time derivative of ``alpha(x)`` along ẋ = f(x): the Lie derivative L_f α.

    .. math:: \\dot\\alpha = \\frac{\\partial \\alpha}{\\partial x} f(x)

    computed exactly in forward mode as ``casadi.jtimes(alpha, x, f)`` (a directional derivative;
    no Jacobian is formed). Signals that are not states (constant references, gains) are constant
    by construction: put a signal in ``x`` with its derivative in ``f`` to include it.
    Source: [F21] Ch. 16, integrator backstepping (α̇₁ in the second step).

    Parameters
    ----------
    alpha : casadi.SX or casadi.MX
        Expression in ``x`` (scalar or vector).
    x : casadi.SX or casadi.MX
        Column vector of state symbols.
    f : casadi.SX, casadi.MX or sequence
        ẋ, same shape as ``x``.

    Returns
    -------
    casadi.SX or casadi.MX
        α̇, of the shape of ``alpha``.

    Examples
    --------
    >>> import casadi as ca
    >>> h, theta = ca.SX.sym("h"), ca.SX.sym("theta")
    >>> lie_derivative(h * theta, ca.vertcat(h, theta), ca.vertcat(1, 2))
    SX((theta+(2.*h)))
    """
    alpha, x, f = _casadi_args(alpha, x, f)
    return ca.jtimes(alpha, x, f)


def time_derivative(alpha, x, f, symbols=None, *, rational=False, record=None, name=None):
    """Time derivative along ẋ = f(x), as CasADi and as SymPy.

    .. math:: \\dot\\alpha = \\frac{\\partial \\alpha}{\\partial x} f(x)

    See :func:`lie_derivative`; the SymPy form is :func:`gnc_sym.symbolic.to_sympy` of it.
    Source: [F21] Ch. 16.

    Parameters
    ----------
    alpha, x, f
        As for :func:`lie_derivative` (SX, so that the SymPy view exists).
    symbols : dict[str, sympy.Expr], optional
        Passed to :func:`to_sympy` (SymPy symbols with assumptions, by CasADi name).
    rational : bool
        Passed to :func:`to_sympy`: constants such as 0.5 become ``Rational(1, 2)``.
    record : gnc_sym.derivation.Derivation, optional
        Writes α, the flow ẋ = f and α̇ by ``jtimes`` (checked there against SymPy's own
        differentiation, ``follows="derivative"``). Return values unchanged.
    name : str, optional
        The name of α in the record (default ``"alpha"``).

    Returns
    -------
    casadi_expr : casadi.SX
    sympy_expr : sympy.Expr or sympy.Matrix
    """
    d = lie_derivative(alpha, x, f)
    d_sp = to_sympy(d, symbols, rational=rational)
    if record is not None:
        a_sp = to_sympy(alpha, symbols, rational=rational)
        xs = [to_sympy(x[i], symbols) for i in range(x.shape[0])]
        fs = [to_sympy(f[i], symbols, rational=rational) for i in range(x.shape[0])]
        nm = name or "alpha"
        chk = {"follows": "model"} if symbols is None and not rational else {}
        a_step = record.add(f"The function {nm} of the states", sympy.Eq(sympy.Symbol(nm), a_sp),
                            "definition (its CasADi expression)",
                            **({**chk, "model": ca.SX(alpha)} if chk else {}))
        record.add("The states move along x_dot = f(x)",
                   sympy.Eq(sympy.Matrix([sympy.Symbol(f"{xi}_dot") for xi in xs]),
                            sympy.Matrix(fs), evaluate=False),
                   "the (reduced) model (its CasADi expression)",
                   **({**chk, "model": ca.SX(f)} if chk else {}))
        record.add(f"{nm}_dot = (d{nm}/dx) f(x), one forward-mode sweep (CasADi jtimes)",
                   sympy.Eq(sympy.Symbol(f"{nm}_dot"), d_sp),
                   "Lie derivative along the dynamics, [F21] Ch. 16", follows="derivative",
                   subs=dict(zip(xs, fs)), ref=a_step)
    return d, d_sp


def lyapunov_derivative(V, x, f, symbols=None, *, rational=False):
    """V̇ of a Lyapunov function candidate along ẋ = f(x), as CasADi and as SymPy.

    .. math:: \\dot V = \\nabla V(x)^\\top f(x)

    Source: Khalil (2002) §4.1 (Lyapunov's direct method); [F21] Ch. 16.

    Parameters
    ----------
    V : casadi.SX
        Scalar function of ``x``.
    x : casadi.SX
        Column vector of state symbols.
    f : casadi.SX or sequence
        ẋ, same shape as ``x``.
    symbols : dict, optional
        Passed to :func:`to_sympy`.
    rational : bool
        Passed to :func:`to_sympy` (``V = 0.5*z**2`` then gives ``z*zdot``, not ``1.0*z*zdot``).

    Returns
    -------
    casadi_expr : casadi.SX
        V̇ (scalar).
    sympy_expr : sympy.Expr
    """
    if not V.is_scalar():
        raise ValueError(f"V must be scalar, got shape {V.shape}")
    return time_derivative(V, x, f, symbols, rational=rational)


def _sym(e):
    if isinstance(e, (ca.SX, ca.MX)):
        return to_sympy(e)
    return sympy.sympify(e)


def _resolve_symbol(v, expr):
    if isinstance(v, (ca.SX, ca.MX)):
        v = v.name()
    if isinstance(v, str):
        for s in expr.free_symbols:
            if s.name == v:
                return s
        return sympy.Symbol(v)
    return sympy.sympify(v)


def integrator_backstepping_step(z_dot, v, z, k, coupling=0, record=None, name=None):
    """One step of integrator backstepping: the (virtual) control that gives ż = −k z − coupling.

    With the error dynamics affine in the (virtual) control v, ż = c(x) + a(x) v, choose

    .. math:: \\alpha = \\frac{-k z - \\mathrm{coupling} - c(x)}{a(x)},
              \\qquad c = ż|_{v=0},\\ a = \\partial ż / \\partial v .

    In the first step ``coupling = 0`` (ż₁ = −k₁z₁ + z₂ once v = α₁ + z₂); in the next step
    ``coupling = z₁`` cancels the cross term z₁z₂ of V̇, giving V̇ = −k₁z₁² − k₂z₂².
    Source: [F21] Ch. 16; Khalil (2002) §14.3. Exam P2 2b: ż₁ = uθ + v with v = −w gives
    α₁ = −k₁z₁ − uθ; ż₂ = −α̇₁ − f − bδ_e with coupling z₁ gives δ_e = (z₁ + k₂z₂ − α̇₁ − f)/b.

    Parameters
    ----------
    z_dot : sympy.Expr or casadi.SX
        ż written with the control symbol ``v`` in it.
    v : sympy.Symbol, str or casadi.SX
        The (virtual) control.
    z : sympy.Expr
        The error variable of this step.
    k : sympy.Expr or float
        The gain (k > 0 for stability).
    coupling : sympy.Expr, optional
        Extra term of the target dynamics, ż = −k z − coupling (typically the previous error).

    record : gnc_sym.derivation.Derivation, optional
        Writes ż with the control, its coefficient a and remainder c, the control α and the
        resulting ż = −k z − coupling (each checked against the step it follows from).
    name : str, optional
        The name of the error variable in the record (default ``str(z)``).

    Returns
    -------
    sympy.Expr
        α, the control law of this step.

    Raises
    ------
    DesignError
        If ż is not affine in ``v`` or ``v`` does not enter ż (a = 0).
    """
    zd = _sym(z_dot)
    vs = _resolve_symbol(v, zd)
    a = sympy.simplify(sympy.diff(zd, vs))
    if a == 0:
        raise DesignError(f"the control {vs} does not enter the error dynamics {zd}")
    if sympy.simplify(sympy.diff(a, vs)) != 0:
        raise DesignError(f"the error dynamics {zd} are not affine in the control {vs}")
    c = sympy.expand(zd.subs(vs, 0))
    num, den = sympy.expand(-_sym(k) * _sym(z) - _sym(coupling) - c), a
    if den.is_number:
        law = sympy.expand(num / den)
    else:
        if den.could_extract_minus_sign():
            num, den = sympy.expand(-num), -den
        law = num / den
    if record is not None:
        nm = name or str(z)
        zdot = sympy.Symbol(f"{nm}_dot")
        last = record.steps[-1] if getattr(record, "steps", None) else None
        if last is not None and isinstance(last.equation, sympy.Equality) \
                and sympy.simplify(last.equation.rhs - zd) == 0:
            first = last   # the caller has just written z_dot with the control in it
        else:
            first = record.add(f"{nm}_dot with the control {vs} in it", sympy.Eq(zdot, zd),
                               "the error dynamics")
        affine = sympy.Add(c, sympy.Mul(a, vs, evaluate=False), evaluate=False)
        record.add(f"It is affine in {vs}: {nm}_dot = c + a {vs}, a = {sympy.sstr(a)}, "
                   f"c = {sympy.sstr(c)}", sympy.Eq(zdot, affine),
                   f"a = d({nm}_dot)/d{vs}, c = {nm}_dot at {vs} = 0", follows="simplify",
                   ref=first)
        target = -_sym(k) * _sym(z) - _sym(coupling)
        record.add(f"Require {nm}_dot = {sympy.sstr(target)}", sympy.Eq(target, affine),
                   "the target error dynamics (integrator backstepping, [F21] Ch. 16; "
                   "Khalil (2002) §14.3)", follows="simplify")
        record.add(f"Choose {vs} so that {nm}_dot = {sympy.sstr(target)}", sympy.Eq(vs, law),
                   f"{vs} = (-k {nm} - coupling - c)/a solves it", follows="solve")
        sub = record.add(f"Substitute {vs} into {nm}_dot", sympy.Eq(zdot, zd.subs(vs, law)),
                         "substitution", follows="substitution", subs={vs: law}, ref=first)
        record.add(f"which simplifies to the target dynamics", sympy.Eq(zdot, target),
                   "algebra", follows="simplify", ref=sub)
    return law


def _numeric_zero(d, n_points, tol, seed):
    """True if ``d`` (scalar SymPy) vanishes at ``n_points`` random real points (|.| <= tol·scale)."""
    syms = sorted(d.free_symbols, key=lambda s: s.name)
    if not syms:
        val = complex(d.evalf())
        return abs(val) <= tol
    fn = sympy.lambdify(syms, d, modules=[np])   # numpy's namespace, no `from numpy import *`
    rng = np.random.default_rng(seed)
    good = 0
    for _ in range(20 * n_points):
        point = []
        for s in syms:
            lo, hi = (0.1, 3.0) if (s.is_positive or s.is_nonnegative) else (-3.0, 3.0)
            point.append(rng.uniform(lo, hi))
        with np.errstate(all="ignore"):
            try:
                val = complex(fn(*point))
            except (ZeroDivisionError, ValueError, OverflowError):
                continue
        if not np.isfinite(val):
            continue
        if abs(val) > tol:
            return False
        good += 1
        if good >= n_points:
            return True
    return False  # could not find enough points where the expression is defined


def check_identity(a, b, n_points=50, tol=1e-9, seed=0):
    """True if a ≡ b: ``sympy.simplify(a - b) == 0``, else a check at random points.

    .. math:: a(x) - b(x) = 0 \\quad \\forall x

    When SymPy cannot simplify a − b to zero, (a − b)/(1 + |a| + |b|) is evaluated at ``n_points``
    seeded random real points (symbols assumed positive are drawn in (0.1, 3), others in (−3, 3);
    points where it is not defined are skipped) and the identity is accepted if it stays within
    ``tol`` at all of them. The numeric fallback is evidence, not proof. Matrices are compared
    entry by entry (different shapes: False).

    Parameters
    ----------
    a, b : sympy.Expr, sympy.Matrix or casadi.SX
    n_points : int
    tol : float
    seed : int

    Returns
    -------
    bool
    """
    A, B = _sym(a), _sym(b)
    if isinstance(A, sympy.MatrixBase) or isinstance(B, sympy.MatrixBase):
        A, B = sympy.Matrix(A), sympy.Matrix(B)
        if A.shape != B.shape:
            return False
        return all(check_identity(x, y, n_points, tol, seed) for x, y in zip(A, B))
    d = A - B
    if d == 0 or sympy.simplify(d) == 0:
        return True
    scale = 1 + sympy.Abs(A) + sympy.Abs(B)
    return _numeric_zero(d / scale, n_points, tol, seed)


def vdot_check(V, z, z_dot, target, **kwargs):
    """Check symbolically that V̇ = ∇V(z)ᵀ ż equals ``target``.

    .. math:: \\dot V = \\sum_i \\frac{\\partial V}{\\partial z_i} \\dot z_i
              \\overset{?}{=} \\mathrm{target}

    e.g. V = ½(z₁² + z₂²), ż₁ = −k₁z₁ + z₂, ż₂ = −z₁ − k₂z₂ gives V̇ = −k₁z₁² − k₂z₂² (exam P2 2b,
    eq. (20)). Source: [F21] Ch. 16; Khalil (2002) §4.1.

    Parameters
    ----------
    V : sympy.Expr or casadi.SX
    z : sequence of sympy.Symbol (or names, or casadi symbols)
    z_dot : sequence of sympy.Expr (same length as z)
    target : sympy.Expr
    **kwargs
        Passed to :func:`check_identity` (``n_points``, ``tol``, ``seed``).

    Returns
    -------
    bool
    """
    Vs = _sym(V)
    zs = [_resolve_symbol(zi, Vs) for zi in z]
    zds = [_sym(e) for e in z_dot]
    if len(zs) != len(zds):
        raise ValueError(f"z has {len(zs)} entries but z_dot has {len(zds)}")
    vdot = sympy.Add(*[sympy.diff(Vs, zi) * zdi for zi, zdi in zip(zs, zds)])
    return check_identity(vdot, target, **kwargs)
