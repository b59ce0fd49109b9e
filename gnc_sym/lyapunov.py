"""Lyapunov certificates by semidefinite programming (cvxpy with the Clarabel solver).

A certificate for ẋ = A x (or for every A in a finite family, i.e. a common quadratic Lyapunov
function) is P = Pᵀ ≻ 0 with AᵀP + PA ⪯ −2λP. Then V = xᵀPx satisfies V̇ ≤ −2λV, so
:math:`\\|x(t)\\| \\le \\sqrt{\\operatorname{cond} P}\\, e^{-\\lambda t} \\|x(0)\\|`: global exponential stability with rate λ
(Khalil, *Nonlinear Systems*, 3rd ed., Thm. 4.10; Boyd et al., *LMIs in System and Control
Theory*, 1994, §5.1). Every certificate is re-verified with numpy eigenvalues after the solve.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import DesignError, ParameterError


@dataclass
class Certificate:
    """P ≻ 0 with AᵢᵀP + PAᵢ ⪯ −2λP for all Aᵢ; ``margin`` is the worst eigenvalue slack found by numpy."""

    P: np.ndarray
    rate: float
    margin: float
    verified: bool

    def as_dict(self):
        """``P`` (nested lists), ``decay_rate`` λ (1/s) and ``verified`` for JSON."""
        return {"P": self.P.tolist(), "decay_rate": self.rate, "verified": self.verified}


def _solve(As, rate, solver):
    import cvxpy as cp

    n = As[0].shape[0]
    P = cp.Variable((n, n), symmetric=True)
    cons = [P >> np.eye(n)]
    for A in As:
        M = A.T @ P + P @ A + 2 * rate * P
        cons.append(0.5 * (M + M.T) << 0)
    prob = cp.Problem(cp.Minimize(cp.trace(P)), cons)
    try:
        prob.solve(solver=solver)
    except cp.error.SolverError:
        return None
    if prob.status not in ("optimal", "optimal_inaccurate") or P.value is None:
        return None
    return 0.5 * (P.value + P.value.T)


def verify(P, As, rate):
    """Largest eigenvalue of AᵢᵀP + PAᵢ + 2λP over the family, scaled by λ_min(P) (must be <= 0),
    and whether P ≻ 0. Pure numpy: the independent check of a solver's answer
    (the inequality of Boyd et al. 1994, §5.1)."""
    As = [np.atleast_2d(np.asarray(A, float)) for A in As]
    lam_min = np.linalg.eigvalsh(P).min()
    worst = max(np.linalg.eigvalsh(A.T @ P + P @ A + 2 * rate * P).max() for A in As)
    return worst / max(lam_min, 1e-300), lam_min > 0


def lyapunov_certificate(A, rate=None, solver="CLARABEL", tol=1e-7, record=None):
    """Find P ≻ 0 with AᵢᵀP + PAᵢ ⪯ −2λP for one matrix or a list of matrices.

    With ``rate`` given, that λ is certified or :class:`DesignError` is raised. With
    ``rate=None`` the largest certifiable λ is found by bisection (bounded by the slowest
    eigenvalue of the family), then backed off slightly so the result verifies robustly.

    Source: Boyd et al. 1994, §5.1 (decay-rate LMI); Khalil 2002, Thm. 4.10 (GES from V).

    With ``record`` (a :class:`gnc_sym.derivation.Derivation`) the LMI, P and its check are
    written to it (:func:`gnc_sym.derivation.record_certificate`).

    A certificate found by an earlier run for the same family, rate, solver and tolerance comes
    from the verified result cache (:func:`gnc_sym.resultcache.cached`; the solver and cvxpy are
    then not loaded): it is used only when :func:`verify` accepts it again here, with the same
    slack bit for bit.

    Returns
    -------
    Certificate with P normalised so that λ_min(P) = 1.
    """
    from .resultcache import cached

    As = A if isinstance(A, (list, tuple)) else [A]
    As = [np.atleast_2d(np.asarray(M, float)) for M in As]
    n = As[0].shape[0] if As else 0
    if n < 1 or any(M.ndim != 2 or M.shape != (n, n) for M in As):
        raise ParameterError("A", "must be a square matrix, or a list of square matrices of one "
                             "size", [M.shape for M in As])
    if not all(np.all(np.isfinite(M)) for M in As):
        raise ParameterError("A", "entries must be finite numbers")

    def check(v):
        P, lam, margin = v
        again, pd = verify(P, As, lam)
        return bool(pd) and again <= tol and float(again) == margin

    P, lam, margin = cached("lyapunov.certificate", {"A": As, "rate": rate, "solver": solver,
                                                     "tol": tol},
                            lambda: _certify(As, rate, solver, tol), check)
    if record is not None:
        from .derivation import record_certificate

        record_certificate(record, As, P, lam)
    return Certificate(P, lam, margin, True)


def _certify(As, rate, solver, tol):
    """(P, λ, slack) of :func:`lyapunov_certificate` by the SDP (bisection on λ when ``rate`` is
    None), P verified by :func:`verify`."""
    scale = max(np.abs(M).max() for M in As) or 1.0
    Asc = [M / scale for M in As]
    if rate is not None:
        lam = rate / scale
    else:
        hi = min(-np.linalg.eigvals(M).real.max() for M in Asc)
        if hi <= 0:
            raise DesignError("lyapunov_certificate: a matrix of the family is not Hurwitz")
        lo = 0.0
        if _solve(Asc, 0.0, solver) is None:
            raise DesignError("lyapunov_certificate: no common quadratic Lyapunov function exists")
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if _solve(Asc, mid, solver) is not None:
                lo = mid
            else:
                hi = mid
            if hi - lo < 1e-6 * max(hi, 1e-9):
                break
        lam = lo * (1 - 1e-4)
    P = _solve(Asc, lam, solver)
    if P is None:
        raise DesignError(f"lyapunov_certificate: no P > 0 certifies decay rate {lam * scale:.6g}")
    P = P / np.linalg.eigvalsh(P).min()
    margin, pd = verify(P, As, lam * scale)
    ok = pd and margin <= tol
    if not ok:
        raise DesignError(f"lyapunov_certificate: the solver's P does not verify (slack {margin:.3g})")
    return P, float(lam * scale), float(margin)
