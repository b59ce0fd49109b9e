"""Controller design on linear models: LQR (Riccati and LMI), pole placement, bandwidth.

Names and return orders follow python-control / MATLAB: ``K, S, E = lqr(A, B, Q, R)`` with the
law u = −K x, S the stabilising Riccati solution and E the closed-loop eigenvalues; ``dlqr`` its
discrete-time form, ``L, P, E = lqe(A, G, C, QN, RN)`` / ``dlqe`` the steady-state Kalman gains.
"""
from __future__ import annotations

import numpy as np

from .errors import DesignError, ParameterError
from .linear import _2d, is_stabilisable


def check_matrix(name, M, rows=None, cols=None, square=False):
    """``M`` as a finite 2-D float array with the wanted shape, or a one-line
    :class:`ParameterError` naming ``name`` (not a number, NaN/inf entries, wrong shape).

    A row given for a one-column matrix of ``rows`` rows is transposed (as :func:`_2d`).
    """
    try:
        A = _2d(M, rows=rows)
    except (TypeError, ValueError):
        raise ParameterError(name, "must be a matrix of numbers", type(M).__name__) from None
    if A.ndim != 2 or A.size == 0:
        raise ParameterError(name, "must be a non-empty 2-D matrix", f"shape {A.shape}")
    if not np.all(np.isfinite(A)):
        i, j = np.argwhere(~np.isfinite(A))[0]
        raise ParameterError(name, f"must have finite entries ({name}[{i},{j}] = {A[i, j]})")
    if square and A.shape[0] != A.shape[1]:
        raise ParameterError(name, "must be square", f"shape {A.shape}")
    want = (rows if rows is not None else A.shape[0], cols if cols is not None else A.shape[1])
    if A.shape != want:
        raise ParameterError(name, f"must be {want[0]}x{want[1]}", f"{A.shape[0]}x{A.shape[1]}")
    return A


def check_poles(poles, n):
    """``n`` finite poles, complex ones in conjugate pairs (a real gain cannot place an unpaired
    complex pole), as a complex array; :class:`ParameterError` naming ``poles`` otherwise."""
    try:
        p = np.asarray(poles, dtype=complex).ravel()
    except (TypeError, ValueError):
        raise ParameterError("poles", "must be numbers", poles) from None
    if p.size != n:
        raise ParameterError("poles", f"{n} poles needed (one per state)", p.size)
    if not np.all(np.isfinite(p)):
        raise ParameterError("poles", "must be finite", p.tolist())
    for z in p[np.abs(p.imag) > 0]:
        tol = 1e-9 * max(1.0, abs(z))
        if np.sum(np.abs(p - z) <= tol) != np.sum(np.abs(p - np.conj(z)) <= tol):
            raise ParameterError("poles", f"complex pole {z} has no conjugate partner; complex "
                                 "poles of a real system come in pairs", p.tolist())
    return p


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


def _lq_data(A, B, Q, R):
    """The data of an LQ problem (continuous or discrete) checked: finite A (square), B (n rows),
    Q (n x n, symmetric positive semidefinite), R (m x m, symmetric positive definite)."""
    A = check_matrix("A", A, square=True)
    n = A.shape[0]
    B = check_matrix("B", B, rows=n)
    Q = _sym_psd(check_matrix("Q", Q, rows=n, cols=n), "Q", strict=False)
    R = _sym_psd(check_matrix("R", R, rows=B.shape[1], cols=B.shape[1]), "R", strict=True)
    return A, B, Q, R


def _check_lqr(A, B, Q, R):
    A, B, Q, R = _lq_data(A, B, Q, R)
    if not is_stabilisable(A, B):
        raise DesignError("(A, B) is not stabilisable: an unstable mode cannot be reached by the input")
    if not is_weight_detectable(A, Q):
        raise DesignError("(A, Q) is not detectable: a mode on or right of the imaginary axis "
                          "is not weighted by Q (weight it, e.g. the integral state)")
    return A, B, Q, R


def care_solution_ok(A, B, Q, R, S, rtol=1e-12):
    r"""Whether ``S`` is the stabilising solution of the continuous algebraic Riccati equation.

    .. math::
        \lVert A^\top S + S A - S B R^{-1} B^\top S + Q \rVert_{\max}
        \le \mathrm{rtol}\,(1 + \lVert A^\top S\rVert_{\max}
        + \lVert S B R^{-1} B^\top S\rVert_{\max} + \lVert Q\rVert_{\max}),

    S symmetric (to the same relative tolerance) and positive semidefinite, and
    :math:`A - B R^{-1} B^\top S` Hurwitz. The stabilising solution is unique (Anderson & Moore,
    *Optimal Control*, 1990, §3.4; Lancaster & Rodman, *Algebraic Riccati Equations*, 1995,
    Thm. 7.9.3), so these conditions identify it; numpy only (the check of a cached
    :func:`care` result, which must not load scipy). scipy's solutions of the exam's 1c/1d
    leave a relative residual of about 3e-15; S off by 2e-12 of itself already fails.
    """
    A, B, Q, R, S = (np.asarray(M, dtype=float) for M in (A, B, Q, R, S))
    n = A.shape[0]
    if S.shape != (n, n) or not np.all(np.isfinite(S)):
        return False
    G = B @ np.linalg.solve(R, B.T)
    AS, SGS = A.T @ S, S @ G @ S
    scale = 1.0 + np.abs(AS).max() + np.abs(SGS).max() + np.abs(Q).max()
    if np.abs(AS + AS.T - SGS + Q).max() > rtol * scale:
        return False
    if np.abs(S - S.T).max() > rtol * (1.0 + np.abs(S).max()):
        return False
    if np.linalg.eigvalsh(0.5 * (S + S.T)).min() < -rtol * (1.0 + np.abs(S).max()):
        return False
    return bool(np.linalg.eigvals(A - G @ S).real.max() < 0)


def care(A, B, Q, R, cache=False):
    """Stabilising solution S of AᵀS + SA − SBR⁻¹BᵀS + Q = 0 (scipy ``solve_continuous_are``).

    With ``cache=True`` the solution goes through the verified result cache
    (:func:`gnc_sym.resultcache.cached`, keyed on the bytes of A, B, Q, R and the package
    source): a stored S is used only when :func:`care_solution_ok` accepts it (numpy only, so a
    warm ``gnc-sym solve`` never imports scipy.linalg). The inputs are not checked here (see
    :func:`lqr`).

    Raises
    ------
    DesignError
        If scipy finds no stabilising solution.
    """
    A, B, Q, R = (np.array(M, dtype=float) for M in (A, B, Q, R))

    def compute():
        import scipy.linalg as sla   # imported where used: a simulation start needs none

        try:
            return sla.solve_continuous_are(A, B, Q, R)
        except (np.linalg.LinAlgError, ValueError) as e:
            raise DesignError(f"lqr: the Riccati equation has no stabilising solution ({e})"
                              ) from None

    if not cache:
        return compute()
    from .resultcache import cached

    return cached("design.care", {"A": A, "B": B, "Q": Q, "R": R}, compute,
                  lambda S: care_solution_ok(A, B, Q, R, S))


def lqr(A, B, Q, R, record=None, cache=False):
    """Continuous-time LQR: minimise ∫ xᵀQx + uᵀRu dt subject to ẋ = Ax + Bu.

    S solves AᵀS + SA − SBR⁻¹BᵀS + Q = 0 (scipy ``solve_continuous_are``, :func:`care`),
    K = R⁻¹BᵀS, u = −Kx, E = eig(A − BK). (Fossen 2021, §16.1; Anderson & Moore, *Optimal
    Control*, 1990.) With ``record`` (a :class:`gnc_sym.derivation.Derivation`) the cost, the
    Riccati equation, S, K and the closed-loop matrix and poles are written to it
    (:func:`gnc_sym.derivation.record_lqr`). ``cache=True``: S from the verified result cache
    (:func:`care`).

    Raises
    ------
    DesignError
        If Q is not PSD, R not PD, (A, B) not stabilisable or (A, Q) not detectable.
    """
    A, B, Q, R = _check_lqr(A, B, Q, R)
    S = care(A, B, Q, R, cache=cache)
    S = 0.5 * (S + S.T)
    K = np.linalg.solve(R, B.T @ S)
    E = np.linalg.eigvals(A - B @ K)
    if not (np.all(np.isfinite(E)) and E.real.max() < 0):
        raise DesignError(f"lqr: the closed loop is not asymptotically stable (max Re λ = "
                          f"{E.real.max():.3g}); (A, Q) is not detectable in practice")
    if record is not None:
        from .derivation import record_lqr

        record_lqr(record, A, B, Q, R, S, K, E)
    return K, S, E


def _dual_checks(fn, A, G, C, QN, RN, NN):
    """Shapes and definiteness of the estimator weights; returns the dual LQR data."""
    A = check_matrix("A", A, square=True)   # finite entries and shapes, as lqr's data
    n = A.shape[0]
    G = check_matrix("G", G, rows=n)
    C = check_matrix("C", C, cols=n)
    QN = _sym_psd(QN, "QN", strict=False)
    RN = _sym_psd(RN, "RN", strict=True)
    if QN.shape != (G.shape[1],) * 2:
        raise DesignError(f"{fn}: QN must be {G.shape[1]}x{G.shape[1]} (one row per column of "
                          f"G), got {QN.shape}")
    if RN.shape != (C.shape[0],) * 2:
        raise DesignError(f"{fn}: RN must be {C.shape[0]}x{C.shape[0]} (one row per output), "
                          f"got {RN.shape}")
    NN = np.zeros((G.shape[1], C.shape[0])) if NN is None else _2d(NN)
    if NN.shape != (G.shape[1], C.shape[0]):
        raise DesignError(f"{fn}: NN must be {G.shape[1]}x{C.shape[0]}, got {NN.shape}")
    return A, G, C, QN, RN, NN


def lqe(A, G, C, QN, RN, NN=None):
    r"""Continuous-time steady-state Kalman(-Bucy) gain, python-control's ``L, P, E = lqe(A, G, C,
    QN, RN[, NN])``.

    For ẋ = A x + B u + G w, y = C x + v with E[w wᵀ] = QN, E[v vᵀ] = RN, E[w vᵀ] = NN, the
    estimator :math:`\dot{\hat x} = A\hat x + B u + L (y - C\hat x)` has the gain

    .. math::
        L = (P C^T + G N_N) R_N^{-1}, \qquad
        A P + P A^T - (P C^T + G N_N) R_N^{-1} (C P + N_N^T G^T) + G Q_N G^T = 0

    (the dual of :func:`lqr`, scipy ``solve_continuous_are(Aᵀ, Cᵀ, G QN Gᵀ, RN, s=G NN)``), and
    E = eig(A − L C). (Kalman & Bucy 1961; Anderson & Moore, *Optimal Filtering*, 1979, §3.4;
    Åström & Murray, *Feedback Systems*, 2nd ed. 2021, §8.4.)

    Raises
    ------
    ParameterError
        A matrix with a non-finite entry or of the wrong shape (as :func:`check_matrix`).
    DesignError
        Weights of the wrong shape or definiteness, (A, C) not detectable, or an estimator
        that is not asymptotically stable (max Re E >= 0: a mode on the imaginary axis
        without process noise, where the Riccati equation has no stabilising solution).
    """
    import scipy.linalg as sla   # imported where used: a simulation start needs none

    from .linear import is_detectable

    A, G, C, QN, RN, NN = _dual_checks("lqe", A, G, C, QN, RN, NN)
    if not is_detectable(A, C):
        raise DesignError("lqe: (A, C) is not detectable: an unstable mode is not seen by the "
                          "outputs")
    try:
        P = sla.solve_continuous_are(A.T, C.T, G @ QN @ G.T, RN, s=G @ NN)
    except (np.linalg.LinAlgError, ValueError) as e:
        raise DesignError(f"lqe: the Riccati equation has no stabilising solution ({e})") from None
    P = 0.5 * (P + P.T)
    L = np.linalg.solve(RN, C @ P + NN.T @ G.T).T
    E = np.linalg.eigvals(A - L @ C)
    if not (np.all(np.isfinite(E)) and E.real.max() < 0):
        raise DesignError(f"lqe: the estimator is not asymptotically stable (max Re λ = "
                          f"{E.real.max():.3g}); a mode on the imaginary axis gets no process "
                          "noise ((A, G QN^1/2) is not stabilisable)")
    return L, P, E


def dlqr(A, B, Q, R, N=None):
    r"""Discrete-time LQR, python-control's ``K, S, E = dlqr(A, B, Q, R[, N])``.

    Minimise :math:`\sum_k x_k^T Q x_k + u_k^T R u_k + 2 x_k^T N u_k` subject to
    :math:`x_{k+1} = A x_k + B u_k`: u = −K x with

    .. math::
        K = (B^T S B + R)^{-1} (B^T S A + N^T), \qquad
        S = A^T S A - (A^T S B + N)(B^T S B + R)^{-1}(B^T S A + N^T) + Q

    (scipy ``solve_discrete_are(A, B, Q, R, s=N)``), E = eig(A − B K), all |E| < 1.
    (Franklin, Powell & Workman, *Digital Control of Dynamic Systems*, 3rd ed. 1998, §9.2.)

    Raises
    ------
    ParameterError
        A matrix with a non-finite entry or of the wrong shape (as :func:`check_matrix`).
    DesignError
        Weights of the wrong shape or definiteness, no stabilising solution.
    """
    A, B, Q, R = _lq_data(A, B, Q, R)   # finite, shapes and definiteness, as lqr's
    n = A.shape[0]
    import scipy.linalg as sla   # imported where used: a simulation start needs none

    N = np.zeros((n, B.shape[1])) if N is None else _2d(N)
    if N.shape != B.shape:
        raise DesignError(f"dlqr: N must be {n}x{B.shape[1]}, got {N.shape}")
    try:
        S = sla.solve_discrete_are(A, B, Q, R, s=N)
    except (np.linalg.LinAlgError, ValueError) as e:
        raise DesignError(f"dlqr: the Riccati equation has no stabilising solution ({e})") from None
    S = 0.5 * (S + S.T)
    K = np.linalg.solve(B.T @ S @ B + R, B.T @ S @ A + N.T)
    E = np.linalg.eigvals(A - B @ K)
    if not (np.all(np.isfinite(E)) and np.abs(E).max() < 1):
        raise DesignError(f"dlqr: the closed loop is not asymptotically stable (max |λ| = "
                          f"{np.abs(E).max():.3g}); (A, Q) is not detectable in practice")
    return K, S, E


def dlqe(A, G, C, QN, RN, NN=None):
    r"""Discrete-time steady-state Kalman gain, python-control's ``L, P, E = dlqe(A, G, C, QN,
    RN[, NN])``.

    For :math:`x_{k+1} = A x_k + B u_k + G w_k`, :math:`y_k = C x_k + v_k` (E[w wᵀ] = QN, E[v vᵀ] = RN,
    E[w vᵀ] = NN), P is the steady-state *prior* covariance and L the predictor gain of
    :math:`\hat x_{k+1} = A\hat x_k + B u_k + L (y_k - C\hat x_k)`:

    .. math::
        P = A P A^T - (A P C^T + G N_N)(C P C^T + R_N)^{-1}(C P A^T + N_N^T G^T) + G Q_N G^T,
        \qquad L = (A P C^T + G N_N)(C P C^T + R_N)^{-1}

    (scipy ``solve_discrete_are(Aᵀ, Cᵀ, G QN Gᵀ, RN, s=G NN)``, the dual of :func:`dlqr`), and
    E = eig(A − L C). The filter (measurement-update) gain is P Cᵀ (C P Cᵀ + R_N)⁻¹ = A⁻¹ L for
    NN = 0. (Anderson & Moore, *Optimal Filtering*, 1979, §4.4; python-control ``dlqe``.)

    Raises
    ------
    ParameterError
        A matrix with a non-finite entry or of the wrong shape (as :func:`check_matrix`).
    DesignError
        Weights of the wrong shape or definiteness, no stabilising solution.
    """
    import scipy.linalg as sla   # imported where used: a simulation start needs none

    A, G, C, QN, RN, NN = _dual_checks("dlqe", A, G, C, QN, RN, NN)
    try:
        P = sla.solve_discrete_are(A.T, C.T, G @ QN @ G.T, RN, s=G @ NN)
    except (np.linalg.LinAlgError, ValueError) as e:
        raise DesignError(f"dlqe: the Riccati equation has no stabilising solution ({e})") from None
    P = 0.5 * (P + P.T)
    L = np.linalg.solve(C @ P @ C.T + RN, C @ P @ A.T + NN.T @ G.T).T
    E = np.linalg.eigvals(A - L @ C)
    if not (np.all(np.isfinite(E)) and np.abs(E).max() < 1):
        raise DesignError(f"dlqe: the estimator is not asymptotically stable (max |λ| = "
                          f"{np.abs(E).max():.3g}); (A, C) is not detectable")
    return L, P, E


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

    A = check_matrix("A", A, square=True)
    n = A.shape[0]
    B = check_matrix("B", B, rows=n)
    poles = check_poles(poles, n)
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
        roots = np.abs(np.r_[np.roots(num), np.roots(den)])   # a constant has no roots
        w_max = 1e4 * max(roots.max(initial=0.0), 1.0)
    w_min = 1e-8 * min(np.abs(np.roots(den)).min(initial=1.0), 1.0) if len(den) > 1 else 1e-8
    w = np.logspace(np.log10(max(w_min, 1e-300)), np.log10(w_max), 4000)
    vals = np.abs(freqresp(num, den, w)) - drop * h0
    idx = np.nonzero(np.sign(vals[:-1]) != np.sign(vals[1:]))[0]
    if len(idx) == 0:
        raise DesignError("bandwidth: |H| never crosses the drop level")
    i = idx[0]
    from scipy.optimize import brentq   # imported where used: a simulation start needs none

    return brentq(g, w[i], w[i + 1], xtol=1e-14, rtol=1e-14)


def bryson(maxima, record=None, names=None):
    """Bryson's rule: weights 1/(largest acceptable value)², one per variable.

    .. math:: Q = \\operatorname{diag}\\left(\\frac{1}{x_{1,\\max}^2}, \\dots,
              \\frac{1}{x_{n,\\max}^2}\\right)

    Source: Bryson & Ho, *Applied Optimal Control*, 1975, §5.4; [F21] §16.1.

    Parameters
    ----------
    maxima : dict or sequence
        Largest acceptable magnitude of each variable (name -> value, or in order); > 0.
    record : gnc_sym.derivation.Derivation, optional
        Writes one step per weight, ``q_name = 1/name_max²``, with its value.
    names : sequence of str, optional
        Names for a sequence of maxima (default ``x1, x2, ...``).

    Returns
    -------
    numpy.ndarray
        The diagonal weight matrix.
    """
    import sympy as sp

    if isinstance(maxima, dict):
        names, vals = list(maxima), [float(v) for v in maxima.values()]
    else:
        vals = [float(v) for v in maxima]
        names = list(names) if names else [f"x{i + 1}" for i in range(len(vals))]
    for n, v in zip(names, vals):
        if not (np.isfinite(v) and v > 0):
            raise DesignError(f"bryson: the largest value of {n} must be > 0, got {v!r}")
    if record is not None:
        for n, v in zip(names, vals):
            mx = sp.Symbol(f"{n}_max", positive=True)
            record.set_values({mx: v})
            record.add(f"Bryson's rule for {n}: the weight is one over the square of its largest "
                       f"acceptable value {v:g}", sp.Eq(sp.Symbol(f"q_{n}"), 1 / mx ** 2),
                       "Bryson & Ho (1975) §5.4", value=1.0 / v ** 2)
    return np.diag([1.0 / v ** 2 for v in vals])


def match_coefficients(char_poly, target, unknowns, s, record=None):
    """Solve for ``unknowns`` so that two monic polynomials in ``s`` have equal coefficients.

    .. math:: s^n + a_{n-1}(k) s^{n-1} + \\dots + a_0(k) = s^n + \\alpha_{n-1} s^{n-1}
              + \\dots + \\alpha_0 \\;\\Rightarrow\\; a_i(k) = \\alpha_i

    (pole placement by coefficient matching; [F21] §15.3, Franklin et al. §7.5). Both polynomials
    are made monic first.

    Parameters
    ----------
    char_poly, target : sympy.Expr
        The closed-loop characteristic polynomial (in the unknown gains) and the desired one.
    unknowns : sequence of sympy.Symbol
    s : sympy.Symbol
    record : gnc_sym.derivation.Derivation, optional
        Writes the two polynomials, the coefficient equations and their solution.

    Returns
    -------
    dict
        unknown -> solution (SymPy).

    Raises
    ------
    DesignError
        If the degrees differ or the equations do not have exactly one solution.
    """
    import sympy as sp

    a, b = sp.Poly(sp.expand(char_poly), s), sp.Poly(sp.expand(target), s)
    a = sp.Poly(sp.expand(a.as_expr() / a.LC()), s)
    b = sp.Poly(sp.expand(b.as_expr() / b.LC()), s)
    if a.degree() != b.degree():
        raise DesignError(f"match_coefficients: degree {a.degree()} against {b.degree()}")
    eqs = [sp.Eq(x, y) for x, y in zip(a.all_coeffs()[1:], b.all_coeffs()[1:])]
    sol = sp.solve(eqs, list(unknowns), dict=True)
    if len(sol) != 1:
        raise DesignError(f"match_coefficients: the coefficient equations have {len(sol)} solutions")
    sol = {k: sp.simplify(v) for k, v in sol[0].items()}
    if record is not None:
        p = sp.Function("p")(s)
        lc = sp.Poly(sp.expand(char_poly), s).LC()
        closed = record.add("The closed-loop characteristic polynomial divided by its leading "
                            "coefficient (monic)",
                            sp.Eq(sp.expand(char_poly) / lc, a.as_expr(), evaluate=False),
                            "det(sI - A_cl) of the closed loop", follows="identity")
        record.add("The desired characteristic polynomial", sp.Eq(p, b.as_expr()),
                   "design specification", prose=True)
        record.add("Equate the coefficients of equal powers of s", tuple(eqs),
                   "two polynomials are equal iff their coefficients are",
                   follows="coefficients", ref=closed, among=(s,))
        record.add(f"Solve the coefficient equations for {', '.join(map(str, unknowns))}",
                   tuple(sp.Eq(k, sol[k]) for k in unknowns), "linear in the gains",
                   follows="solve")
    return sol
