"""State estimation: discrete and LTV Kalman filters, Luenberger/INS observers, LTV Gramian.

Everything is vehicle independent and built from a :class:`gnc_sym.model.Model`:

- :func:`ltv_matrices`: A(p) = ∂f/∂x, B = ∂f/∂u, E = ∂f/∂v, C(p) = ∂h/∂x, D(p) = ∂h/∂u and the noise
  couplings of the outputs, as exact Jacobians (CasADi AD) of a model that is linear in x, u and
  the noise; p holds the time-varying parameters (e.g. a measured attitude).
- :func:`discretise`: :math:`\\Phi = e^{Ah}`, :math:`\\Gamma = \\int_0^h e^{As} ds\\, B`,
  :math:`Q_d = \\int_0^h e^{As} E Q_c E^\\top e^{A^\\top s} ds` by their
  Taylor series (Van Loan's integrals written as series, so that they are CasADi expressions and can
  be evaluated per step for an LTV system and generated to C). :func:`gnc_sym.linear.c2d` is the
  exact (expm) version for LTI systems.
- :class:`KalmanFilter` (:func:`ltv_kalman_filter`, :func:`discrete_kalman_filter`): predict and
  update as CasADi Functions; the update processes the measurements one scalar at a time in Joseph
  form, P⁺ = (I − K hᵀ) P (I − K hᵀ)ᵀ + K r Kᵀ, with a 0/1 mask for missing measurements, and the
  covariance is symmetrised after every operation; ``update="ud"`` uses Bierman's factorised UDUᵀ
  update instead (:func:`ud_factor`), PSD by construction on ill-conditioned measurements
  (docs/estimation.md says when to choose which).
- :func:`luenberger` (the INS observer (45)-(46) for the INS model), :func:`error_dynamics` and
  :func:`sampled_observer_step` (IMU-rate prediction, correction when a fix arrives).
- :func:`observability_gramian`: W(t₀, t₁) = ∫ Φᵀ(t, t₀) Cᵀ(t) C(t) Φ(t, t₀) dt for an LTV system.
- :func:`ldl_pivots`, :func:`nees`: symbolic LDLᵀ factorisation (positive-definiteness check inside
  generated code) and the normalised estimation error squared eᵀ P⁻¹ e.

References
----------
- [F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley
  2021, Ch. 13-14 (Kalman filter, INS, observers).
- [BS01] Y. Bar-Shalom, X. R. Li, T. Kirubarajan, *Estimation with Applications to Tracking and
  Navigation*, Wiley 2001: §5.2 (Joseph form), §5.4 (NEES and its chi-square test), §7.4
  (sequential processing of uncorrelated measurements).
- [Bi77] G. J. Bierman, *Factorization Methods for Discrete Sequential Estimation*, Academic
  Press 1977, §III.2 (UDUᵀ factorisation), §V.3 (the UD measurement update).
- [GA15] M. S. Grewal, A. P. Andrews, *Kalman Filtering: Theory and Practice*, 4th ed., Wiley
  2015, §7.2 (the ill-conditioned example), §7.5 (Bierman's UD update).
- [VL78] C. F. Van Loan, "Computing integrals involving the matrix exponential", IEEE TAC 23(3), 1978.
- [Ch70] C.-T. Chen, *Linear System Theory and Design*, 1970/1984: the observability Gramian of an
  LTV system (Thm. 5-9).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .errors import DesignError, ParameterError
from .simulate import rk4_step

__all__ = ["LTVMatrices", "ltv_matrices", "discretise", "ldl_pivots", "ud_factor", "nees",
           "KalmanFilter", "ltv_kalman_filter", "discrete_kalman_filter", "luenberger",
           "error_dynamics", "sampled_observer_step", "observability_gramian"]


# --------------------------------------------------------------------------------------------
# Matrices from a model
# --------------------------------------------------------------------------------------------

@dataclass
class LTVMatrices:
    """ẋ = A(p) x + B(p) u + E(p) v, z = C(p) x + D(p) u + F(p) v + G(p) w, from a model's Jacobians.

    ``fn`` is a CasADi Function ``p -> (A, B, E, C, D, F, G)``; :meth:`at` evaluates it to numpy.
    F is the coupling of the process noise into the measurements (nonzero means correlated process
    and measurement noise), G the measurement-noise coupling.
    """

    fn: ca.Function
    state_names: list
    input_names: list
    process_noise: list
    measurement_noise: list
    output_names: list
    param_names: list
    exprs: dict

    nx = property(lambda s: len(s.state_names))
    nu = property(lambda s: len(s.input_names))
    nv = property(lambda s: len(s.process_noise))
    nz = property(lambda s: len(s.output_names))

    def at(self, p):
        """Numeric matrices at the parameters ``p`` as a dict ``A, B, E, C, D, F, G``.

        ``p`` by name (a dict with every parameter, e.g. ``{"phi": 0.1, ..., "r": 0.02}``) or a
        full-length sequence in the order of ``param_names``; nothing is broadcast.
        """
        from .errors import ModelError

        if isinstance(p, dict):
            unknown = [k for k in p if k not in self.param_names]
            missing = [k for k in self.param_names if k not in p]
            if unknown or missing:
                raise ModelError(f"LTV matrices: parameters by name {self.param_names}; "
                                 + (f"unknown {unknown}" if unknown else f"missing {missing}"))
            p = [p[k] for k in self.param_names]
        p = np.asarray(p, float).ravel()
        if p.size != len(self.param_names):
            raise ModelError(f"LTV matrices: {len(self.param_names)} parameter values needed in the "
                             f"order {self.param_names} (or a dict by name), got {p.size}")
        vals = self.fn(p)
        return {k: np.array(v, dtype=float) for k, v in zip("ABECDFG", vals)}


def ltv_matrices(model, inputs, process_noise, measurement_noise=()):
    """Exact Jacobians of a model that is linear in its states, inputs and noise (exam (39)-(40)).

    .. math::
        A = \\partial f/\\partial x,\\ B = \\partial f/\\partial u,\\ E = \\partial f/\\partial v,
        \\quad C = \\partial h/\\partial x,\\ D = \\partial h/\\partial u,
        \\ F = \\partial h/\\partial v,\\ G = \\partial h/\\partial w

    They may depend on the model's parameters p (time-varying, e.g. R(Θ(t))), but not on x, u or
    the noise; f and h must vanish at x = u = v = w = 0. The model's inputs are split by name into
    known inputs ``inputs``, process noise and measurement noise (every input must be in one list).

    Parameters
    ----------
    model : gnc_sym.model.Model
    inputs, process_noise, measurement_noise : sequence of str
        Input names by role.

    Returns
    -------
    LTVMatrices

    Raises
    ------
    DesignError
        The model is not linear (a Jacobian depends on x, u or the noise, or f(0) ≠ 0).
    """
    roles = [list(inputs), list(process_noise), list(measurement_noise)]
    given = [n for r in roles for n in r]
    if sorted(given) != sorted(model.input_names):
        raise ValueError(f"every input of '{model.name}' must have exactly one role; inputs are "
                         f"{model.input_names}, roles cover {given}")
    x = model.x
    u, v, w = (ca.vertcat(*[model.sym(n) for n in r]) if r else ca.SX(0, 1) for r in roles)
    f, h = model.f_expl_expr, model.y
    J = {"A": ca.jacobian(f, x), "B": ca.jacobian(f, u), "E": ca.jacobian(f, v),
         "C": ca.jacobian(h, x), "D": ca.jacobian(h, u), "F": ca.jacobian(h, v),
         "G": ca.jacobian(h, w)}
    allv = ca.vertcat(x, u, v, w)
    for k, M in J.items():
        if ca.depends_on(M, allv):
            raise DesignError(f"ltv_matrices: {k} of '{model.name}' depends on the states, inputs or "
                              "noise: the model is not linear (use an extended Kalman filter)")
    zero = ca.DM.zeros(allv.shape[0], 1)
    f0 = ca.Function("f0", [allv, model.p], [ca.substitute(ca.vertcat(f, h), allv, zero)])
    f0v = np.array(f0(zero, model.param_values())).ravel() if model.params else \
        np.array(f0(zero, ca.DM(0, 1))).ravel()
    if np.any(np.abs(f0v) > 1e-12):
        raise DesignError(f"ltv_matrices: f or h of '{model.name}' is not zero at the origin "
                          "(an affine term; make it an input)")
    fn = ca.Function(f"{model.name}_ltv", [model.p], [J[k] for k in "ABECDFG"], ["p"],
                     list("ABECDFG"))
    return LTVMatrices(fn, model.state_names, roles[0], roles[1], roles[2], model.output_names,
                       model.param_names, J)


# --------------------------------------------------------------------------------------------
# Discretisation by series (per step, symbolic)
# --------------------------------------------------------------------------------------------

def discretise(A, B, E, Qc, h, order=6):
    """Zero-order-hold Φ, Γ and Van Loan's Q_d as truncated Taylor series (CasADi or numbers).

    .. math::
        \\Phi = \\sum_{k=0}^{K} \\frac{(Ah)^k}{k!},\\quad
        \\Gamma = \\sum_{k=0}^{K} \\frac{A^k h^{k+1}}{(k+1)!} B,\\quad
        Q_d = \\sum_{k=0}^{K} \\frac{h^{k+1}}{(k+1)!} \\mathcal{L}^k(E Q_c E^\\top),
        \\ \\mathcal{L}(X) = A X + X A^\\top

    :math:`Q_d` is [VL78]'s integral :math:`\\int_0^h e^{As} E Q_c E^\\top e^{A^\\top s} ds` expanded term
    by term (each term is symmetric). The truncation error is
    :math:`O((\\|A\\|h)^{K+1}/(K+1)!)`; use it where ‖A‖h ≪ 1 (an IMU
    step), and :func:`gnc_sym.linear.c2d` (exact expm) for LTI systems and long steps.

    Parameters
    ----------
    A, B, E, Qc : casadi.SX/DM or array_like
        Continuous-time matrices; Qc the process-noise intensity (units² · s).
    h : float
        Step (s), > 0.
    order : int
        K, the highest power of A kept.

    Returns
    -------
    Phi, Gamma, Qd : casadi matrices (``casadi.DM`` for numeric inputs).
    """
    if not (h > 0):
        raise ParameterError("h", "must be > 0", h)
    A, B, E, Qc = (M if isinstance(M, (ca.SX, ca.MX)) else ca.DM(np.atleast_2d(np.asarray(M, float)))
                   for M in (A, B, E, Qc))
    n = A.shape[0]
    Phi, Gam, Qd = ca.DM.eye(n), B * h, ca.DM.zeros(n, n)
    Ak = ca.DM.eye(n)
    X = ca.mtimes([E, Qc, E.T])
    for k in range(order + 1):
        c = h ** (k + 1) / math.factorial(k + 1)
        if k > 0:
            Ak = ca.mtimes(Ak, A)
            Phi = Phi + Ak * (h ** k / math.factorial(k))
            Gam = Gam + ca.mtimes(Ak, B) * c
            X = ca.mtimes(A, X) + ca.mtimes(X, A.T)
        Qd = Qd + X * c
    return Phi, Gam, 0.5 * (Qd + Qd.T)


# --------------------------------------------------------------------------------------------
# Symbolic helpers
# --------------------------------------------------------------------------------------------

def ldl_pivots(P):
    """LDLᵀ factorisation of a symmetric matrix, written out symbolically (no pivoting).

    .. math:: P = L \\operatorname{diag}(d) L^\\top, \\quad
              d_j = P_{jj} - \\sum_{k<j} L_{jk}^2 d_k

    P ≻ 0 if and only if every pivot d_j > 0 (Sylvester). As CasADi expressions this gives a
    positive-definiteness check and a solve inside generated code.

    Returns
    -------
    L : list of lists (unit lower triangular, entries casadi expressions)
    d : list of casadi expressions
    """
    n = P.shape[0]
    L = [[None] * n for _ in range(n)]
    d = [None] * n
    for j in range(n):
        d[j] = P[j, j] - sum((L[j][k] ** 2 * d[k] for k in range(j)), 0)
        L[j][j] = 1
        for i in range(j + 1, n):
            L[i][j] = (P[i, j] - sum((L[i][k] * L[j][k] * d[k] for k in range(j)), 0)) / d[j]
    return L, d


def nees(e, P):
    """Normalised estimation error squared ε = eᵀ P⁻¹ e ([BS01] §5.4), via :func:`ldl_pivots`.

    With y = L⁻¹ e (forward substitution), ε = Σ y_j² / d_j. For a consistent filter
    ε ~ χ²(n).
    """
    L, d = ldl_pivots(P)
    n = P.shape[0]
    y = []
    for i in range(n):
        y.append(e[i] - sum((L[i][k] * y[k] for k in range(i)), 0))
    return sum((y[i] ** 2 / d[i] for i in range(n)), 0)


def _sym(M):
    return 0.5 * (M + M.T)


def _predict(x, P, u, Phi, Gam, Qd):
    return ca.mtimes(Phi, x) + ca.mtimes(Gam, u), _sym(ca.mtimes([Phi, P, Phi.T]) + Qd)


def _update(x, P, z, u, H, Dz, r, mask):
    """Sequential scalar Joseph-form updates; row i skipped (K = 0) where mask_i = 0."""
    n = P.shape[0]
    I = ca.DM.eye(n)
    for i in range(H.shape[0]):
        hi = H[i, :].T
        innov = z[i] - ca.mtimes(H[i, :], x) - (ca.mtimes(Dz[i, :], u) if Dz.shape[1] else 0)
        Ph = ca.mtimes(P, hi)
        s = ca.mtimes(hi.T, Ph) + r[i]
        K = mask[i] * Ph / s
        x = x + K * innov
        IKH = I - ca.mtimes(K, hi.T)
        P = _sym(ca.mtimes([IKH, P, IKH.T]) + r[i] * ca.mtimes(K, K.T))
    return x, P


def ud_factor(P):
    """UDUᵀ factorisation of a symmetric PSD matrix, written out symbolically (no pivoting).

    .. math:: P = U \\operatorname{diag}(d) U^\\top,\\quad
              d_j = P_{jj} - \\sum_{k>j} U_{jk}^2 d_k,\\quad
              U_{ij} = \\Big(P_{ij} - \\sum_{k>j} U_{ik} U_{jk} d_k\\Big) / d_j\\ (i < j)

    with U unit upper triangular, worked from the last column to the first (Bierman 1977,
    *Factorization Methods for Discrete Sequential Estimation*, §III.2; Grewal & Andrews,
    *Kalman Filtering*, 4th ed. 2015, §7.5). A pivot that rounding makes negative is set to 0 and
    a zero pivot gets a zero column of U (P is then singular and that column is arbitrary), so
    the factors always describe a PSD matrix.

    Parameters
    ----------
    P : casadi.SX (n, n)
        Symmetric; only the upper triangle is read.

    Returns
    -------
    U : casadi.SX (n, n), unit upper triangular
    d : list of casadi.SX, the n pivots (>= 0)
    """
    n = P.shape[0]
    U = [[ca.SX(1.0) if i == j else ca.SX(0.0) for j in range(n)] for i in range(n)]
    d = [None] * n
    for j in range(n - 1, -1, -1):
        dj = P[j, j] - sum((U[j][k] ** 2 * d[k] for k in range(j + 1, n)), 0)
        dj = ca.fmax(dj, 0)
        d[j] = dj
        for i in range(j):
            num = P[i, j] - sum((U[i][k] * U[j][k] * d[k] for k in range(j + 1, n)), 0)
            U[i][j] = ca.if_else(dj > 0, num / ca.if_else(dj > 0, dj, 1), 0)
    return ca.vertcat(*[ca.horzcat(*row) for row in U]), d


def _bierman(x, U, d, hi, innov, r, mask):
    """One scalar measurement in Bierman's UD form (Bierman 1977, §V.3; Grewal & Andrews §7.5).

    f = Uᵀh, v_j = d_j f_j, α₀ = r; for j = 1..n: α_j = α_{j−1} + f_j v_j,
    d_j⁺ = d_j α_{j−1}/α_j, U_ij⁺ = U_ij − (f_j/α_{j−1}) b_i, b_i ← b_i + U_ij v_j (i < j),
    b_j = v_j; then K = b/α_n, x⁺ = x + K (z − hᵀx). Where mask = 0 the factors and x are kept.
    """
    n = len(d)
    f = [sum((U[k, j] * hi[k] for k in range(j + 1)), 0) for j in range(n)]
    v = [d[j] * f[j] for j in range(n)]
    a = r
    b = [None] * n
    Un = [[U[i, j] for j in range(n)] for i in range(n)]
    dn = list(d)
    for j in range(n):
        a_old = a
        a = a_old + f[j] * v[j]
        dn[j] = d[j] * a_old / a
        b[j] = v[j]
        lam = -f[j] / a_old
        for i in range(j):
            Uij = Un[i][j]
            Un[i][j] = Uij + b[i] * lam
            b[i] = b[i] + Uij * v[j]
    K = ca.vertcat(*b) / a
    x = x + mask * K * innov
    Un = ca.vertcat(*[ca.horzcat(*row) for row in Un])
    U = mask * Un + (1 - mask) * U
    d = [mask * dn[j] + (1 - mask) * d[j] for j in range(n)]
    return x, U, d


def _ud_compose(U, d):
    """P = U diag(d) Uᵀ, its upper triangle computed once and mirrored (exactly symmetric)."""
    n = len(d)
    P = [[None] * n for _ in range(n)]
    for i in range(n):
        for j in range(i, n):
            P[i][j] = sum((U[i, k] * U[j, k] * d[k] for k in range(j, n)), 0)
            P[j][i] = P[i][j]
    return ca.vertcat(*[ca.horzcat(*row) for row in P])


def _update_ud(x, P, z, u, H, Dz, r, mask):
    """Sequential scalar updates on the UDUᵀ factors of P (factorised once, recomposed once)."""
    U, d = ud_factor(P)
    for i in range(H.shape[0]):
        hi = H[i, :].T
        innov = z[i] - ca.mtimes(H[i, :], x) - (ca.mtimes(Dz[i, :], u) if Dz.shape[1] else 0)
        x, U, d = _bierman(x, U, d, hi, innov, r[i], mask[i])
    return x, _ud_compose(U, d)


UPDATES = {"joseph": _update, "ud": _update_ud}


def _check_update(update):
    if update not in UPDATES:
        raise ParameterError("update", f"must be one of {sorted(UPDATES)}", update)
    return UPDATES[update]


def _check_variances(r, name):
    r = np.asarray(r, dtype=float).ravel()
    if np.any(~np.isfinite(r)) or np.any(r <= 0):
        raise ParameterError(name, "measurement variances must be finite and > 0", r.tolist())
    return r


def _check_cov(Q, n, name):
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    if Q.shape != (n, n):
        raise ParameterError(name, f"must be a {n}x{n} matrix", f"shape {Q.shape}")
    if not np.all(np.isfinite(Q)) or np.abs(Q - Q.T).max() > 1e-12 * max(1.0, np.abs(Q).max()):
        raise ParameterError(name, "must be a finite symmetric matrix")
    if np.linalg.eigvalsh(Q).min() < -1e-12 * max(1.0, np.abs(Q).max()):
        raise ParameterError(name, "must be positive semidefinite (no negative variances)")
    return Q


# --------------------------------------------------------------------------------------------
# Kalman filters
# --------------------------------------------------------------------------------------------

@dataclass
class KalmanFilter:
    """A Kalman filter as CasADi Functions (all SX, generatable to C).

    - ``predict(x, P, u, p) -> (x_prior, P_prior)``: x⁻ = Φ x + Γ u, P⁻ = Φ P Φᵀ + Q_d;
    - ``update(x, P, z, u, p, mask) -> (x_post, P_post)``: sequential scalar updates (Joseph
      form, or Bierman's UD form when ``update_form == "ud"``), innovation z_i − H_i x − D_i u,
      measurement i used where mask_i = 1;
    - ``step(x, P, z, u, p, mask) -> (x_next, P_next, x_post, P_post)``: update then predict;
    - ``cov_step(P, p, mask) -> P_next``: the same covariance recursion alone.

    ``p`` is the vector of time-varying parameters (empty for an LTI filter); ``r`` the measurement
    variances (diagonal R), ``names`` the state names.
    """

    predict: ca.Function
    update: ca.Function
    step: ca.Function
    cov_step: ca.Function
    h: float
    r: np.ndarray
    names: list
    nx: int
    nu: int
    nz: int
    npar: int
    update_form: str = "joseph"


def _build_kf(name, Phi, Gam, Qd, H, Dz, r, p, names, update="joseph"):
    upd_fn = UPDATES[update]
    n, m, nz = Phi.shape[0], Gam.shape[1], H.shape[0]
    x, P = ca.SX.sym("x", n), ca.SX.sym("P", n, n)
    u, z, mask = ca.SX.sym("u", m), ca.SX.sym("z", nz), ca.SX.sym("mask", nz)
    xp, Pp = _predict(x, P, u, Phi, Gam, Qd)
    xu, Pu = upd_fn(x, P, z, u, H, Dz, r, mask)
    xn, Pn = _predict(xu, Pu, u, Phi, Gam, Qd)
    pred = ca.Function(f"{name}_predict", [x, P, u, p], [xp, Pp], ["x", "P", "u", "p"],
                       ["x_prior", "P_prior"])
    upd = ca.Function(f"{name}_update", [x, P, z, u, p, mask], [xu, Pu],
                      ["x", "P", "z", "u", "p", "mask"], ["x_post", "P_post"])
    step = ca.Function(f"{name}_step", [x, P, z, u, p, mask], [xn, Pn, xu, Pu],
                       ["x", "P", "z", "u", "p", "mask"], ["x_next", "P_next", "x_post", "P_post"])
    cov = ca.Function(f"{name}_cov_step", [P, p, mask], [Pn], ["P", "p", "mask"], ["P_next"])
    return KalmanFilter(pred, upd, step, cov, None, np.asarray(r, float), list(names), n, m, nz,
                        p.shape[0], update)


def ltv_kalman_filter(ltv: LTVMatrices, h, Qc, r, order=6, name="ltv_kf", update="joseph"):
    """Discrete-time LTV Kalman filter for ẋ = A(p)x + B(p)u + E(p)v, z = C(p)x + D(p)u + w.

    Per step the continuous matrices are evaluated at the current parameters p_k (e.g. the
    measured attitude and rates) and discretised with :func:`discretise` (ZOH, Van Loan series),
    then :class:`KalmanFilter`'s predict/update are applied ([F21] Ch. 13, discrete KF;
    [BS01] §5.2 Joseph form). Process noise entering the measurements (F ≠ 0, ERRATA 20) is not
    modelled as a cross-covariance: include its effect in ``r`` if wanted.

    Parameters
    ----------
    ltv : LTVMatrices
    h : float
        Sampling interval (s).
    Qc : array_like (nv, nv)
        Continuous process-noise intensity of v (PSD).
    r : array_like (nz,)
        Measurement-noise variances (diagonal R), > 0.
    order : int
        Series order of :func:`discretise`.
    update : {"joseph", "ud"}
        Form of the measurement update; see :func:`discrete_kalman_filter`.

    Returns
    -------
    KalmanFilter
    """
    _check_update(update)
    Qc = _check_cov(Qc, ltv.nv, "Qc")
    r = _check_variances(r, "R")
    if r.size != ltv.nz:
        raise ParameterError("R", f"must have {ltv.nz} variances", r.size)
    p = ca.SX.sym("p", len(ltv.param_names))
    A, B, E, C, D, _F, _G = ltv.fn(p)
    Phi, Gam, Qd = discretise(A, B, E, ca.DM(Qc), h, order)
    kf = _build_kf(name, Phi, Gam, Qd, C, D, r, p, ltv.state_names, update)
    kf.h = float(h)
    return kf


def discrete_kalman_filter(Phi, Gamma, H, Qd, r, D=None, names=None, name="kf", update="joseph"):
    """Discrete-time Kalman filter :math:`x_{k+1} = \\Phi x_k + \\Gamma u_k + w_k`, :math:`z_k = H x_k + D u_k + v_k`.

    Constant matrices, e.g. from :func:`gnc_sym.linear.c2d` (Van Loan). Same Functions as
    :func:`ltv_kalman_filter` with an empty parameter vector ([F21] Ch. 13; [BS01] §5.2).

    Parameters
    ----------
    Phi, Gamma, H, Qd : array_like
    r : array_like
        Measurement variances (diagonal R), > 0.
    D : array_like, optional
        Feedthrough (default 0).
    update : {"joseph", "ud"}
        Form of the measurement update; both process the measurements one scalar at a time and
        take and return the full covariance P.

        - ``"joseph"`` (default): P⁺ = (I − K hᵀ) P (I − K hᵀ)ᵀ + K r Kᵀ ([BS01] §5.2). Exact
          enough whenever the measurements are not much more precise than the prior along the
          directions they observe; cheapest to read and to generate.
        - ``"ud"``: Bierman's UDUᵀ update (:func:`ud_factor`; Bierman 1977 §V.3; Grewal &
          Andrews 2015 §7.5): P is factorised once, each scalar measurement updates U and
          D (d_j⁺ = d_j α_{j−1}/α_j, a ratio of positive numbers), and P = U D Uᵀ is recomposed,
          so the result is symmetric positive semidefinite by construction. Choose it when a
          measurement is many orders of magnitude more precise than the prior along what it
          observes (R ≪ H P Hᵀ, e.g. Grewal & Andrews' example P₀ = I, H = [[1, 1, 1],
          [1, 1, 1 + δ]], R = δ² I for δ ≲ 1e-6), where the Joseph form loses positive
          definiteness to round-off. Cost: one factorisation per update (≈ n³/6) and O(n²)
          per scalar measurement, against O(n³) per scalar measurement for Joseph, so it is
          not slower (4.4k against 20.5k SX operations for 9 states and 6 measurements).
          ``mask`` must then be 0 or 1 (a fractional mask is not a scaled gain here).

    Returns
    -------
    KalmanFilter
    """
    _check_update(update)
    Phi = np.atleast_2d(np.asarray(Phi, float))
    n = Phi.shape[0]
    Gamma = np.asarray(Gamma, float).reshape(n, -1)
    H = np.atleast_2d(np.asarray(H, float))
    if H.shape[1] != n:
        raise ParameterError("H", f"must have {n} columns", f"shape {H.shape}")
    Qd = _check_cov(Qd, n, "Qd")
    r = _check_variances(r, "R")
    if r.size != H.shape[0]:
        raise ParameterError("R", f"must have {H.shape[0]} variances", r.size)
    D = np.zeros((H.shape[0], Gamma.shape[1])) if D is None else np.asarray(D, float)
    return _build_kf(name, ca.DM(Phi), ca.DM(Gamma), ca.DM(Qd), ca.DM(H), ca.DM(D), r,
                     ca.SX(0, 1), names or [f"x{i}" for i in range(n)], update)


# --------------------------------------------------------------------------------------------
# Observers
# --------------------------------------------------------------------------------------------

def _zero_noise(model, noise):
    v = ca.vertcat(*[model.sym(n) for n in noise]) if noise else ca.SX(0, 1)
    f = ca.substitute(model.f_expl_expr, v, ca.DM.zeros(v.shape[0], 1))
    h = ca.substitute(model.y, v, ca.DM.zeros(v.shape[0], 1))
    known = [n for n in model.input_names if n not in noise]
    u = ca.vertcat(*[model.sym(n) for n in known]) if known else ca.SX(0, 1)
    return f, h, u, known


def luenberger(model, L, noise=(), outputs=None, name=None):
    """Observer x̂̇ = f(x̂, u, p) + L (y − h(x̂, u, p)) for a model, its noise inputs set to zero.

    For the INS model (41)-(43) with L = [K₁; K₂] this is exactly the exam's (45)-(46):
    p̂̇ = v̂ + K₁(z₁ − p̂), v̂̇ = R z₂ + gⁿ + K₂(z₁ − p̂) ([F21] Ch. 14, fixed-gain observers).

    Parameters
    ----------
    model : Model
    L : array_like (nx, ny)
        Observer gain.
    noise : sequence of str
        Inputs that are noise (set to zero in the observer).
    outputs : sequence of str, optional
        The measured outputs (default all).

    Returns
    -------
    casadi.Function ``(xhat, u, y, p) -> xhat_dot``; ``u`` the known inputs in model order.
    """
    f, h, u, _ = _zero_noise(model, list(noise))
    outs = outputs or model.output_names
    idx = [model.output_names.index(o) for o in outs]
    h = h[idx]
    L = np.atleast_2d(np.asarray(L, float))
    if L.shape != (model.x.shape[0], len(idx)):
        raise ParameterError("L", f"must be {model.x.shape[0]}x{len(idx)}", f"shape {L.shape}")
    xh = ca.SX.sym("xhat", model.x.shape[0])
    y = ca.SX.sym("y", len(idx))
    fh = ca.substitute(f + ca.mtimes(ca.DM(L), y - h), model.x, xh)
    return ca.Function(name or f"{model.name}_observer", [xh, u, y, model.p], [fh],
                       ["xhat", "u", "y", "p"], ["xhat_dot"])


def error_dynamics(model, L, noise=(), outputs=None):
    """Error dynamics x̃ = x − x̂ of :func:`luenberger` for a model linear in x: x̃̇ = (A − L C) x̃ + …

    Returns the SX matrix A_e(p) = ∂f/∂x − L ∂h/∂x (noise-free) and whether it depends on the
    parameters p (for the INS it does not: the error dynamics are the same for every R(t)).
    """
    f, h, _u, _ = _zero_noise(model, list(noise))
    outs = outputs or model.output_names
    idx = [model.output_names.index(o) for o in outs]
    Ae = ca.jacobian(f, model.x) - ca.mtimes(ca.DM(np.atleast_2d(L)), ca.jacobian(h[idx], model.x))
    if ca.depends_on(Ae, model.x):
        raise DesignError("error_dynamics: the model is not linear in its states")
    return Ae, bool(ca.depends_on(Ae, model.p)) if model.params else False


def sampled_observer_step(model, L, h, T_fix, noise=(), outputs=None, name=None):
    """IMU-rate observer step with a correction when a position fix arrives.

    .. math::
        \\hat x^+ = \\hat x + m_k T_{fix} L (y_k - h(\\hat x)), \\qquad
        \\hat x_{k+1} = \\mathrm{RK4}_h(f(\\cdot, u_k, p_k), \\hat x^+)

    with m_k = 1 at a fix (every T_fix seconds) and 0 otherwise: the continuous gain L of
    :func:`luenberger` applied as an impulse of the same area per fix interval (the discrete
    counterpart of (45)-(46); between fixes the INS dead-reckons, [F21] Ch. 14).

    Returns
    -------
    casadi.Function ``(xhat, u, y, p, mask) -> xhat_next``.
    """
    f, hh, u, _ = _zero_noise(model, list(noise))
    outs = outputs or model.output_names
    idx = [model.output_names.index(o) for o in outs]
    hh = hh[idx]
    L = np.atleast_2d(np.asarray(L, float))
    xh, y, mask = ca.SX.sym("xhat", model.x.shape[0]), ca.SX.sym("y", len(idx)), ca.SX.sym("mask")
    corr = xh + mask * T_fix * ca.mtimes(ca.DM(L), y - ca.substitute(hh, model.x, xh))
    fx = ca.Function("f", [model.x, u, model.p], [f])
    step = rk4_step(fx, h)
    xn = step(corr, u, model.p)
    return ca.Function(name or f"{model.name}_observer_step", [xh, u, y, model.p, mask], [xn],
                       ["xhat", "u", "y", "p", "mask"], ["xhat_next"])


# --------------------------------------------------------------------------------------------
# Observability of an LTV system
# --------------------------------------------------------------------------------------------

def observability_gramian(A_of_t, C_of_t, t0, t1, steps=2000, backend="vm"):
    """Observability Gramian of ẋ = A(t) x, z = C(t) x ([Ch70] Thm. 5-9).

    .. math::
        W(t_0, t_1) = \\int_{t_0}^{t_1} \\Phi^\\top(t, t_0) C^\\top(t) C(t) \\Phi(t, t_0)\\, dt,
        \\qquad \\dot\\Phi = A(t)\\Phi,\\ \\Phi(t_0, t_0) = I

    (x(t₀) is determined by z on [t₀, t₁] iff W ≻ 0). Φ and W are integrated together with the
    RK4 step of :func:`gnc_sym.simulate.rk4_step`, time as a state, folded over ``steps``.

    Parameters
    ----------
    A_of_t, C_of_t : casadi.Function
        t -> A(t) (n x n) and t -> C(t) (m x n).
    t0, t1 : float
        Interval (s), t1 > t0.
    steps : int
    backend : {"vm", "c"}

    Returns
    -------
    numpy.ndarray (n, n), symmetric.
    """
    if not t1 > t0:
        raise ParameterError("t1", "must be > t0", t1)
    n = A_of_t.size1_out(0)
    s = ca.SX.sym("s", 1 + 2 * n * n)
    t = s[0]
    Phi = ca.reshape(s[1:1 + n * n], n, n)
    C = C_of_t(t)
    A = A_of_t(t)
    dPhi = ca.mtimes(A, Phi)
    dW = ca.mtimes([Phi.T, C.T, C, Phi])
    f = ca.Function("gramian_rhs", [s], [ca.vertcat(1, ca.vec(dPhi), ca.vec(dW))], ["x"], ["xdot"])
    step = rk4_step(f, (t1 - t0) / steps, name="gramian_step")
    run = step.fold(steps)
    run = ca.Function("gramian_run", [run.mx_in(0)], [run(run.mx_in(0))])
    if backend == "c":
        from .codegen import compile_function
        run = compile_function(run)
    s0 = np.concatenate([[t0], np.eye(n).ravel(order="F"), np.zeros(n * n)])
    sf = np.array(run(s0)).ravel()
    W = sf[1 + n * n:].reshape(n, n, order="F")
    return 0.5 * (W + W.T)
