"""Controller design on linear models: LQR (Riccati and LMI), pole placement, bandwidth.

Names and return orders follow python-control / MATLAB: ``K, S, E = lqr(A, B, Q, R)`` with the
law u = −K x, S the stabilising Riccati solution and E the closed-loop eigenvalues.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from scipy.optimize import brentq

from .errors import DesignError
from .linear import _2d, is_stabilisable


def is_weight_detectable(A, Q, rtol=1e-10):
    """(A, Q) detectable: rank [λI − A; Q] = n for every eigenvalue λ of A with Re λ >= 0.

    For Q ⪰ 0, :math:`\\ker Q = \\ker Q^{1/2}`, so the PBH test is made on Q itself (Kailath 1980, §2.4;
    Anderson & Moore 1990, §3.4: the ARE has a stabilising solution iff (A, B) is stabilisable and
    :math:`(A, Q^{1/2})` detectable). Taking square roots of Q's eigenvalues would turn a zero eigenvalue
    computed as 1e-17 into 3e-9, a weight that passes any rank tolerance. The blocks are scaled as a
    whole (‖λI − A‖ and ‖Q‖), never row by row: a row of round-off in Q must not become a weight.
    """
    A = _2d(A)
    n = A.shape[0]
    Q = _2d(Q, rows=n)
    qn = np.linalg.norm(Q, 2)
    if qn == 0:
        return bool(np.all(np.linalg.eigvals(A).real < 0))
    for lam in np.linalg.eigvals(A):
        if lam.real >= -1e-9 * max(1.0, abs(lam)):
            top = lam * np.eye(n) - A
            tn = max(np.linalg.norm(top, 2), abs(lam), 1e-300)
            s = np.linalg.svd(np.vstack([top / tn, Q / qn]), compute_uv=False)
            if np.sum(s > rtol * s.max()) < n:
                return False
    return True


def _sym_psd(M, name, strict):
    M = _2d(M)
    if M.shape[0] != M.shape[1]:
        raise DesignError(f"{name} must be square, got shape {M.shape}")
    if not np.allclose(M, M.T, atol=1e-12 * max(1.0, np.abs(M).max())):
        raise DesignError(f"{name} must be symmetric")
    ev = np.linalg.eigvalsh(M)
    tol = 1e-12 * max(1.0, np.abs(ev).max())
    if strict and ev.min() <= tol:
        raise DesignError(f"{name} must be positive definite (smallest eigenvalue {ev.min():.3g})")
    if not strict and ev.min() < -tol:
        raise DesignError(f"{name} must be positive semidefinite (smallest eigenvalue {ev.min():.3g})")
    return 0.5 * (M + M.T)


def _check_lqr(A, B, Q, R):
    A = _2d(A)
    n = A.shape[0]
    B = _2d(B, rows=n)
    Q = _sym_psd(Q, "Q", strict=False)
    R = _sym_psd(R, "R", strict=True)
    if Q.shape != (n, n):
        raise DesignError(f"Q must be {n}x{n}, got {Q.shape}")
    if R.shape != (B.shape[1],) * 2:
        raise DesignError(f"R must be {B.shape[1]}x{B.shape[1]}, got {R.shape}")
    if not is_stabilisable(A, B):
        raise DesignError("(A, B) is not stabilisable: an unstable mode cannot be reached by the input")
    if not is_weight_detectable(A, Q):
        raise DesignError("(A, Q) is not detectable: a mode on or right of the imaginary axis "
                          "is not weighted by Q (weight it, e.g. the integral state)")
    return A, B, Q, R


def lqr(A, B, Q, R):
    """Continuous-time LQR: minimise ∫ xᵀQx + uᵀRu dt subject to ẋ = Ax + Bu.

    S solves AᵀS + SA − SBR⁻¹BᵀS + Q = 0 (scipy ``solve_continuous_are``), K = R⁻¹BᵀS, u = −Kx,
    E = eig(A − BK). (Fossen 2021, §16.1; Anderson & Moore, *Optimal Control*, 1990.)

    Raises
    ------
    DesignError
        If Q is not PSD, R not PD, (A, B) not stabilisable or (A, Q) not detectable.
    """
    A, B, Q, R = _check_lqr(A, B, Q, R)
    try:
        S = sla.solve_continuous_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as e:
        raise DesignError(f"lqr: the Riccati equation has no stabilising solution ({e})") from None
    S = 0.5 * (S + S.T)
    K = np.linalg.solve(R, B.T @ S)
    E = np.linalg.eigvals(A - B @ K)
    if not (np.all(np.isfinite(E)) and E.real.max() < 0):
        raise DesignError(f"lqr: the closed loop is not asymptotically stable (max Re λ = "
                          f"{E.real.max():.3g}); (A, Q) is not detectable in practice")
    return K, S, E


def lqr_lmi(A, B, Q, R, solver="CLARABEL"):
    """LQR as a semidefinite programme (cvxpy, Clarabel): the maximal solution of the Riccati
    inequality is the stabilising ARE solution (Willems 1971; Boyd et al., *LMIs in System and
    Control Theory*, 1994, §7.3).

    maximise trace(S) subject to [[AᵀS + SA + Q, SB], [BᵀS, R]] ⪰ 0, S = Sᵀ.

    Returns K = R⁻¹BᵀS, S, E like :func:`lqr`. Variables are scaled by ‖Q‖ for conditioning.
    """
    import cvxpy as cp

    A, B, Q, R = _check_lqr(A, B, Q, R)
    n, m = B.shape
    scale = max(np.abs(Q).max(), np.abs(R).max(), 1e-12)
    Qs, Rs = Q / scale, R / scale
    S = cp.Variable((n, n), symmetric=True)
    M = cp.bmat([[A.T @ S + S @ A + Qs, S @ B], [B.T @ S, Rs]])
    prob = cp.Problem(cp.Maximize(cp.trace(S)), [0.5 * (M + M.T) >> 0])
    prob.solve(solver=solver)
    if S.value is None:
        raise DesignError(f"lqr_lmi: the SDP failed ({prob.status})")
    Sv = 0.5 * (S.value + S.value.T) * scale
    K = np.linalg.solve(R, B.T @ Sv)
    return K, Sv, np.linalg.eigvals(A - B @ K)


def place(A, B, poles):
    """State feedback u = −Kx placing eig(A − BK) at ``poles``.

    Single input: Ackermann's formula K = [0 … 0 1] 𝒞⁻¹ φ(A), φ(s) = Π(s − pᵢ) (works for repeated
    poles). Several inputs: scipy's ``place_poles`` (Kautz, Nichols & Van Dooren 1985).
    """
    from scipy.signal import place_poles

    A = _2d(A)
    n = A.shape[0]
    B = _2d(B, rows=n)
    poles = np.asarray(poles, dtype=complex)
    if len(poles) != n:
        raise DesignError(f"place: {n} poles needed, got {len(poles)}")
    if B.shape[1] == 1:
        from .linear import ctrb

        Cm = ctrb(A, B)
        if np.linalg.matrix_rank(Cm) < n:
            raise DesignError("place: (A, B) is not controllable")
        coeffs = np.real_if_close(np.poly(poles))
        phiA = sum(c * np.linalg.matrix_power(A, n - i) for i, c in enumerate(coeffs))
        e = np.zeros(n)
        e[-1] = 1.0
        return np.real(np.atleast_2d(e @ np.linalg.solve(Cm, phiA)))
    return place_poles(A, B, poles).gain_matrix


def omega_n_from_bandwidth(zeta, omega_b):
    """Natural frequency of ω_n²/(s² + 2ζω_n s + ω_n²) whose −3 dB (|H| = 1/√2) bandwidth is ω_b:

    ω_b = ω_n √(1 − 2ζ² + √(4ζ⁴ − 4ζ² + 2))  (Fossen 2021, §15.3, eq. for the bandwidth of a
    second-order system).

    ``zeta`` and ``omega_b`` may be CasADi symbols: the same relation is then a CasADi expression
    (e.g. a design computed inside generated code from run-time parameters), without the checks.
    """
    import casadi as ca

    # 4ζ⁴ − 4ζ² + 2 = a² + 1 with a = 1 − 2ζ²; for a < 0 use a + √(a²+1) = 1/(√(a²+1) − a),
    # which avoids the cancellation of the printed form for large ζ
    if isinstance(zeta, (ca.SX, ca.MX)) or isinstance(omega_b, (ca.SX, ca.MX)):
        a = 1 - 2 * zeta ** 2
        g = ca.if_else(a >= 0, a + ca.hypot(a, 1.0), 1.0 / (ca.hypot(a, 1.0) - a))
        return omega_b / ca.sqrt(g)
    if zeta <= 0 or omega_b <= 0:
        raise DesignError("omega_n_from_bandwidth: zeta and omega_b must be > 0")
    a = 1 - 2 * zeta**2
    g = a + np.hypot(a, 1.0) if a >= 0 else 1.0 / (np.hypot(a, 1.0) - a)
    return omega_b / np.sqrt(g)


def freqresp(num, den, w):
    """H(jω) of the rational function num(s)/den(s) (coefficients, highest power first)."""
    s = 1j * np.asarray(w, dtype=float)
    return np.polyval(num, s) / np.polyval(den, s)


def bandwidth(num, den, drop=1 / np.sqrt(2), w_max=None):
    """The lowest frequency where |H(jω)| = drop·|H(0)|, i.e. the −3.0103 dB point for
    drop = 1/√2 (not −3.000 dB; see ERRATA 10). Found by bracketing and Brent's method.
    Definition of the closed-loop bandwidth: Fossen 2021, §15.3; Franklin, Powell & Emami-Naeini,
    *Feedback Control of Dynamic Systems*, §6.1. ``num``, ``den``: polynomial coefficients in s
    (highest power first); returns ω in the units of s (rad/s).
    """
    h0 = abs(freqresp(num, den, [0.0])[0])
    g = lambda w: abs(freqresp(num, den, [w])[0]) - drop * h0  # noqa: E731
    if w_max is None:  # well past every pole and zero of H
        roots = np.abs(np.r_[np.roots(num), np.roots(den)]) if len(den) > 1 else np.zeros(0)
        w_max = 1e4 * max(roots.max(initial=0.0), 1.0)
    w_min = 1e-8 * min(np.abs(np.roots(den)).min(initial=1.0), 1.0) if len(den) > 1 else 1e-8
    w = np.logspace(np.log10(max(w_min, 1e-300)), np.log10(w_max), 4000)
    vals = np.abs(freqresp(num, den, w)) - drop * h0
    idx = np.nonzero(np.sign(vals[:-1]) != np.sign(vals[1:]))[0]
    if len(idx) == 0:
        raise DesignError("bandwidth: |H| never crosses the drop level")
    i = idx[0]
    return brentq(g, w[i], w[i + 1], xtol=1e-14, rtol=1e-14)
