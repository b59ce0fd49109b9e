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
           "error_dynamics", "sampled_observer_step", "observability_gramian",
           "luenberger_model", "kalman_observer", "kalman_filter_model", "kalman_start",
           "gamma_p", "chi2_quantile"]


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
    if A.shape[1] != n:
        raise ParameterError("A", "must be square (n x n)", f"shape {A.shape}")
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


def gamma_p(a, x):
    r"""Regularised lower incomplete gamma function P(a, x) = γ(a, x)/Γ(a), a > 0, x ≥ 0.

    .. math::
        P(a, x) = \frac{x^a e^{-x}}{\Gamma(a + 1)} \sum_{k=0}^{\infty}
        \frac{x^k}{(a + 1)(a + 2) \cdots (a + k)}

    (Abramowitz & Stegun 6.5.4 and 6.5.29; Numerical Recipes 3rd ed. §6.2), the terms summed
    until they no longer change the sum; the prefactor in logarithms (``math.lgamma``). Plain
    Python: the check of a cached :func:`chi2_quantile`, which must not load scipy. Absolute
    error about a·1e-15 for x up to a few times a (the series has about x terms; against
    scipy's ``special.gammainc``).
    """
    a, x = float(a), float(x)
    if not (a > 0 and x >= 0 and math.isfinite(x)):
        raise ParameterError("x", "must be finite and >= 0 (and a > 0)", (a, x))
    if x == 0:
        return 0.0
    term = total = 1.0
    k = 0
    while True:
        k += 1
        term *= x / (a + k)
        if total + term == total:
            break
        total += term
    return min(1.0, math.exp(a * math.log(x) - x - math.lgamma(a + 1.0)) * total)


def chi2_quantile(q, dof, cache=False):
    r"""Quantile of the chi-square distribution: F⁻¹(q; k) = 2 P⁻¹(k/2, q).

    P⁻¹ is scipy's ``special.gammaincinv`` (what ``scipy.stats.chi2.ppf`` computes, bitwise, without
    loading scipy.stats); the NEES consistency bounds of [BS01] §5.4. ``cache=True``: through
    the verified result cache (:func:`gnc_sym.resultcache.cached`), a stored value x used only
    when :math:`|P(k/2, x/2) - q| \le 2\cdot 10^{-15} (k/2 + 10)` by :func:`gamma_p` (plain
    Python, so that a warm ``gnc-sym solve`` imports no scipy): for k = 90 this refuses a value
    off by more than about 3e-13 of itself.
    """
    q, dof = float(q), float(dof)
    if not (0 < q < 1):
        raise ParameterError("q", "must be in (0, 1)", q)
    if not dof > 0:
        raise ParameterError("dof", "must be > 0", dof)

    def compute():
        from scipy.special import gammaincinv

        return 2 * float(gammaincinv(dof / 2, q))

    if not cache:
        return compute()
    from .resultcache import cached

    tol = 2e-15 * (dof / 2 + 10)   # gamma_p's rounding grows with a = k/2
    return cached("estimation.chi2_quantile", {"q": q, "dof": dof}, compute,
                  lambda x: type(x) is float and x > 0 and abs(gamma_p(dof / 2, x / 2) - q) <= tol)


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


def ud_factor(P, with_check=False):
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

    with_check : bool
        Also return ``ok``: 1 when every pivot before clamping is >= −1e-9 max_j |P_jj| (P is
        PSD up to rounding) and none is NaN, else 0. The clamp alone would turn a NaN or a
        clearly indefinite P (e.g. −I) into a valid-looking one.

    Returns
    -------
    U : casadi.SX (n, n), unit upper triangular
    d : list of casadi.SX, the n pivots (>= 0)
    ok : casadi.SX, only with ``with_check``
    """
    n = P.shape[0]
    U = [[ca.SX(1.0) if i == j else ca.SX(0.0) for j in range(n)] for i in range(n)]
    d = [None] * n
    scale = ca.mmax(ca.fabs(ca.diag(P))) if n else ca.SX(0)
    ok = ca.SX(1)
    for j in range(n - 1, -1, -1):
        dj = P[j, j] - sum((U[j][k] ** 2 * d[k] for k in range(j + 1, n)), 0)
        ok = ok * (dj >= -1e-9 * scale)      # false for NaN too
        dj = ca.fmax(dj, 0)
        d[j] = dj
        for i in range(j):
            num = P[i, j] - sum((U[i][k] * U[j][k] * d[k] for k in range(j + 1, n)), 0)
            U[i][j] = ca.if_else(dj > 0, num / ca.if_else(dj > 0, dj, 1), 0)
    Um = ca.vertcat(*[ca.horzcat(*row) for row in U])
    return (Um, d, ok) if with_check else (Um, d)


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
    """Sequential scalar updates on the UDUᵀ factors of P (factorised once, recomposed once).

    A prior P that is NaN or not PSD (a pivot below −1e-9 max |P_jj|) makes x⁺ and P⁺ NaN, so
    the fault stays visible as with the Joseph form (the factorisation's clamp would hide it).
    """
    U, d, ok = ud_factor(P, with_check=True)
    for i in range(H.shape[0]):
        hi = H[i, :].T
        innov = z[i] - ca.mtimes(H[i, :], x) - (ca.mtimes(Dz[i, :], u) if Dz.shape[1] else 0)
        x, U, d = _bierman(x, U, d, hi, innov, r[i], mask[i])
    poison = ca.if_else(ok, 0, np.nan)
    return x + poison, _ud_compose(U, d) + poison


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
    variances (diagonal R), ``names`` the state names. The Functions take and return CasADi
    values (for code generation and symbolic use); :meth:`filter` runs a measurement sequence
    and returns numpy arrays.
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

    def filter(self, z, x0, P0, u=None, p=None, mask=None) -> dict:
        """Run the filter over a measurement sequence numerically; numpy arrays out.

        For k = 0 … N−1: update with z_k (where mask_k = 1), then predict with u_k, p_k
        (:attr:`step`). ``z`` (N, nz); ``u`` (N, nu) or None (zeros); ``p`` (N, npar), one
        vector (npar,) for every step, or None; ``mask`` (N, nz) or None (all ones).

        Returns
        -------
        dict
            ``x_post`` (N, nx) and ``P_post`` (N, nx, nx), the estimates after each update;
            ``x_prior`` (N+1, nx) and ``P_prior`` (N+1, nx, nx), starting with (x0, P0) and
            then the prediction after each step; ``names`` the state names. numpy arrays, never
            CasADi DM.
        """
        z = np.atleast_2d(np.asarray(z, float))
        N = z.shape[0]
        if z.shape[1] != self.nz:
            raise ParameterError("z", f"must have {self.nz} columns (one per measurement)",
                                 f"shape {z.shape}")
        x = np.asarray(x0, float).reshape(self.nx)
        P = _check_cov(P0, self.nx, "P0")
        U = np.zeros((N, self.nu)) if u is None else np.asarray(u, float).reshape(N, self.nu)
        if p is None:
            Pp = np.zeros((N, self.npar))
        else:
            Pp = np.asarray(p, float)
            Pp = np.tile(Pp.reshape(1, self.npar), (N, 1)) if Pp.ndim == 1 else \
                Pp.reshape(N, self.npar)
        Mk = np.ones((N, self.nz)) if mask is None else np.asarray(mask, float).reshape(N,
                                                                                       self.nz)
        xs, Ps = np.empty((N + 1, self.nx)), np.empty((N + 1, self.nx, self.nx))
        xu, Pu = np.empty((N, self.nx)), np.empty((N, self.nx, self.nx))
        xs[0], Ps[0] = x, P
        for k in range(N):
            xn, Pn, xa, Pa = self.step(xs[k], Ps[k], z[k], U[k], Pp[k], Mk[k])
            xs[k + 1], Ps[k + 1] = np.array(xn).ravel(), np.array(Pn)
            xu[k], Pu[k] = np.array(xa).ravel(), np.array(Pa)
        return {"x_post": xu, "P_post": Pu, "x_prior": xs, "P_prior": Ps,
                "names": list(self.names)}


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
    from .design import check_matrix

    _check_update(update)
    Phi = check_matrix("Phi", Phi, square=True)
    n = Phi.shape[0]
    Gamma = np.zeros((n, 0)) if np.size(Gamma) == 0 else check_matrix("Gamma", Gamma, rows=n)
    H = check_matrix("H", H, cols=n)
    Qd = _check_cov(Qd, n, "Qd")
    r = _check_variances(r, "R")
    if r.size != H.shape[0]:
        raise ParameterError("R", f"must have {H.shape[0]} variances", r.size)
    D = np.zeros((H.shape[0], Gamma.shape[1])) if D is None or np.size(D) == 0 else \
        check_matrix("D", D, rows=H.shape[0], cols=Gamma.shape[1])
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


def error_dynamics(model, L, noise=(), outputs=None, record=None):
    """Error dynamics x̃ = x − x̂ of :func:`luenberger` for a model linear in x: x̃̇ = (A − L C) x̃ + …

    Returns the SX matrix A_e(p) = ∂f/∂x − L ∂h/∂x (noise-free) and whether it depends on the
    parameters p (for the INS it does not: the error dynamics are the same for every R(t)).
    With ``record`` (a :class:`gnc_sym.derivation.Derivation`), A, C, L and A_e are written to
    it (:func:`gnc_sym.derivation.record_error_dynamics`).
    """
    f, h, _u, _ = _zero_noise(model, list(noise))
    outs = outputs or model.output_names
    idx = [model.output_names.index(o) for o in outs]
    Ae = ca.jacobian(f, model.x) - ca.mtimes(ca.DM(np.atleast_2d(L)), ca.jacobian(h[idx], model.x))
    if ca.depends_on(Ae, model.x):
        raise DesignError("error_dynamics: the model is not linear in its states")
    dep = bool(ca.depends_on(Ae, model.p)) if model.params else False
    if record is not None:
        from .derivation import record_error_dynamics

        record_error_dynamics(record, ca.jacobian(f, model.x), ca.jacobian(h[idx], model.x),
                              np.atleast_2d(L), Ae, dep, f=f, h=h[idx], x=model.x, p=model.p)
    return Ae, dep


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
# Observers as Models (named states, inputs, parameters: composed by interconnect)
# --------------------------------------------------------------------------------------------

def _observer_frame(model, noise, outputs, suffix, name, kind, states=None):
    """A new Model with the estimate states ``<x><suffix>``, the known inputs and the measured
    outputs as inputs (by their names), the model's parameters; and the model's f, h, A, C in
    the observer's symbols (noise inputs set to zero). ``states``: the estimated subset, whose
    dynamics and measurements must not depend on the other states."""
    from .model import Model, _suggest

    sel = list(states) if states is not None else model.state_names
    for n in sel:
        if n not in model.state_names:
            raise ParameterError("states", f"'{n}' is not a state of model '{model.name}' "
                                 f"(states: {', '.join(model.state_names)})"
                                 f"{_suggest(n, model.state_names)}")

    noise = [noise] if isinstance(noise, str) else list(noise)
    for n in noise:
        if n not in model.input_names:
            raise ParameterError("noise", f"'{n}' is not an input of model '{model.name}' "
                                 f"(inputs: {', '.join(model.input_names)})"
                                 f"{_suggest(n, model.input_names)}")
    outs = list(outputs or model.output_names)
    if not outs:
        raise ParameterError("outputs", f"model '{model.name}' has no outputs to measure")
    for o in outs:
        if o not in model.output_names:
            raise ParameterError("outputs", f"'{o}' is not an output of model '{model.name}' "
                                 f"(outputs: {', '.join(model.output_names)})"
                                 f"{_suggest(o, model.output_names)}")
    o = Model(name or f"{model.name}_{kind}",
              description=f"{kind} of {model.name} from the measurements {', '.join(outs)}")
    used = set(model.state_names) | set(model.input_names) | set(model.param_names)
    xs = []
    for v in (model.var(n) for n in sel):
        nm = f"{v.name}{suffix}"
        if nm in used or nm in outs:
            raise ParameterError("suffix", f"estimate '{nm}' clashes with a variable of model "
                                 f"'{model.name}'; choose another suffix", suffix)
        xs.append(o.state(nm, unit=v.unit, doc=f"estimate of {v.name}"))
    known = [v for v in model.inputs if v.name not in noise]
    us = [o.input(v.name, unit=v.unit, doc=v.doc) for v in known]
    ys = [o.input(k, unit=model.output_units.get(k, ""), doc=f"measured {k}") for k in outs]
    ps = [o.param(v.name, v.default, unit=v.unit, domain=v.domain, doc=v.doc)
          for v in model.params]
    zero = {n: 0.0 for n in noise}
    sub_from = ca.vertcat(*[model.sym(n) for n in sel], *[model.sym(v.name) for v in known],
                          model.p, *[model.sym(n) for n in noise])
    sub_to = ca.vertcat(*xs, *us, *ps, *[ca.DM(zero[n]) for n in noise]) if (
        xs or us or ps or noise) else ca.SX(0, 1)
    idx = [model.output_names.index(k) for k in outs]
    isel = [model.state_names.index(n) for n in sel]
    f = ca.substitute(model.f_expl_expr[isel], sub_from, sub_to)
    h = ca.substitute(model.y[idx], sub_from, sub_to)
    others = [n for n in model.state_names if n not in sel]
    for n in others:
        if ca.depends_on(ca.vertcat(f, h), model.sym(n)):
            raise ParameterError("states", f"the dynamics or measurements of {sel} depend on "
                                 f"'{n}', which is not estimated; add it to states=")
    xo = ca.vertcat(*xs)
    return o, xo, ca.vertcat(*us) if us else ca.SX(0, 1), ca.vertcat(*ys), f, h, outs, known


def _gain_params(o, L, rows, cols, prefix):
    return ca.vertcat(*[ca.horzcat(*[o.param(f"{prefix}_{r}_{c}", float(L[i, j]),
                                             doc=f"observer gain from {c} to {r}")
                                     for j, c in enumerate(cols)]) for i, r in enumerate(rows)])


def luenberger_model(model, L, noise=(), outputs=None, name=None, suffix="_hat",
                     gain_prefix="L", states=None):
    """The observer x̂̇ = f(x̂, u, p) + L (y − h(x̂, u, p)) as a :class:`~gnc_sym.model.Model`.

    The same law as :func:`luenberger` (Luenberger 1964; [F21] Ch. 14 fixed-gain observers), with
    named ports, so that an observer-based loop is composed by :func:`gnc_sym.model.interconnect`:

    - states ``<x><suffix>`` (e.g. ``psi_hat``; units of x), the estimates, which a controller
      takes under those names (:func:`gnc_sym.control.state_feedback` with ``inputs=``);
    - inputs: the model's known inputs under their names (e.g. the rudder ``delta`` the
      controller also sends to the plant) and the measured outputs under their names (e.g.
      ``psi_m``, fed by the plant's output);
    - parameters: the model's (same names: one parameter with the plant's in a loop) and the
      gains ``<gain_prefix>_<x>_<y>`` with L's values as defaults (run-time values).

    Parameters
    ----------
    model : Model
    L : array_like (nx, ny)
        Observer gain, rows in state order, columns in the order of ``outputs``.
    noise : sequence of str
        Inputs that are noise (zero in the observer).
    outputs : sequence of str, optional
        The measured outputs (default all).
    name, suffix, gain_prefix : str, optional
    states : sequence of str, optional
        Estimate only these states (default all), e.g. the sway-yaw-heading part of a vessel
        whose position states do not feed them (refused by name when they do).

    Returns
    -------
    Model
    """
    o, xo, _u, y, f, h, outs, _k = _observer_frame(model, noise, outputs, suffix, name,
                                                   "observer", states)
    sel = list(states) if states is not None else model.state_names
    L = np.atleast_2d(np.asarray(L, float))
    if L.shape != (len(sel), len(outs)):
        raise ParameterError("L", f"must be {len(sel)}x{len(outs)} (states "
                             f"{sel} by outputs {outs})", f"shape {L.shape}")
    Ls = _gain_params(o, L, sel, outs, gain_prefix)
    fh = f + ca.mtimes(Ls, y - h)
    o.set_dynamics({v.name: fh[i] for i, v in enumerate(o.states)})
    return o


def _linearisation(model, noise, outs, x0, u0, params, states):
    sys = model.linearise(x0, u0, params=params)
    iw = [model.input_names.index(n) for n in noise]
    io = [sys.output_names.index(k) for k in outs]
    ix = [model.state_names.index(n) for n in states]
    return sys.A[np.ix_(ix, ix)], sys.B[np.ix_(ix, iw)], sys.C[np.ix_(io, ix)]


def kalman_observer(model, QN, RN, noise, outputs=None, x0=None, u0=None, params=None, NN=None,
                    name=None, suffix="_hat", gain_prefix="L", states=None):
    """Steady-state (continuous-time) Kalman filter as a Model: :func:`luenberger_model` with the
    gain of :func:`gnc_sym.design.lqe`.

    For ẋ = f(x, u, w, p), y = h(x, u, p) + v linearised at (x0, u0) (by name; the model's
    :meth:`~gnc_sym.model.Model.linearise` rule for missing values), A = ∂f/∂x, G = ∂f/∂w (the
    columns of the ``noise`` inputs), C = ∂h/∂x of the measured outputs:
    L = (P Cᵀ + G N_N) R_N⁻¹ with P the stabilising solution of the filter Riccati equation
    (Kalman & Bucy 1961; Anderson & Moore, *Optimal Filtering*, 1979, §3.4). By the separation
    principle, a state feedback on these estimates has the closed-loop poles
    eig(A − B K) ∪ eig(A − L C).

    Parameters
    ----------
    QN : array_like (nw, nw)
        Process-noise intensity of the ``noise`` inputs.
    RN : array_like (ny, ny)
        Measurement-noise intensity of the measured outputs.
    noise : sequence of str
        The process-noise inputs of the model (>= 1).

    Returns
    -------
    Model
        Gains in its parameters ``L_<x>_<y>``.
    """
    from .design import lqe

    noise = [noise] if isinstance(noise, str) else list(noise)
    if not noise:
        raise ParameterError("noise", "a Kalman filter needs at least one process-noise input")
    o, *_rest = _observer_frame(model, noise, outputs, suffix, name, "kalman", states)  # checks
    outs = list(outputs or model.output_names)
    sel = list(states) if states is not None else model.state_names
    A, G, C = _linearisation(model, noise, outs, x0, u0, params, sel)
    L, _P, _E = lqe(A, G, C, QN, RN, NN)
    return luenberger_model(model, L, noise=noise, outputs=outs, name=name or
                            f"{model.name}_kalman", suffix=suffix, gain_prefix=gain_prefix,
                            states=sel)


def _pname(a, b):
    return f"P_{a}_{b}"


def kalman_filter_model(model, Qc, R, noise, outputs=None, name=None, suffix="_hat"):
    r"""A time-varying (continuous-discrete) Kalman filter as a Model, for a model linear in x.

    Prediction over each step by the model's dynamics, the covariance by the Riccati ODE;
    correction at the start of every step (:meth:`~gnc_sym.model.Model.set_update`) by the
    sequential scalar Joseph-form update of :func:`discrete_kalman_filter` ([BS01] §5.2, §7.4):

    .. math::
        \dot{\hat x} = f(\hat x, u, 0, p), \qquad
        \dot P = A P + P A^T + G Q_c G^T, \qquad
        A = \partial f/\partial x,\ G = \partial f/\partial w,

        \hat x^+ = \hat x + K (z - C \hat x - D u), \quad
        P^+ = (I - K C) P (I - K C)^T + K R K^T, \quad K = P C^T (C P C^T + R)^{-1}

    (Gelb, *Applied Optimal Estimation*, 1974, Table 4.4-1, the continuous-discrete filter).
    A, G, C, D may depend on the parameters and the known inputs (an LTV model, e.g. a measured
    attitude as an input), so the gain varies with them and with P.

    Its states are the estimates ``<x><suffix>`` and the covariance's upper triangle
    ``P_<xi>_<xj>`` (i <= j, in state order; give the initial covariance with
    :func:`kalman_start`); its inputs are the known inputs and the measured outputs (by name), so
    it composes by :func:`gnc_sym.model.interconnect`. Simulate it with the measurement
    interval as the step: ``Model.step(h)``.

    Parameters
    ----------
    Qc : array_like (nw, nw)
        Continuous process-noise intensity of the ``noise`` inputs (PSD).
    R : array_like (ny,) or (ny, ny) diagonal
        Measurement-noise variances of the measured outputs, > 0 (per sample).
    noise : sequence of str
        The model's process-noise inputs.

    Returns
    -------
    Model
    """
    noise = [noise] if isinstance(noise, str) else list(noise)
    o, xo, u, y, f, h, outs, known = _observer_frame(model, noise, outputs, suffix, name,
                                                     "kf")
    n = len(model.states)
    Qc = _check_cov(Qc, len(noise), "Qc")
    r = np.asarray(R, float)
    r = np.diag(r) if r.ndim == 2 else r
    r = _check_variances(r, "R")
    if r.size != len(outs):
        raise ParameterError("R", f"must have {len(outs)} variances (outputs {outs})", r.size)
    # A, G, C, D in the observer's symbols (zero noise)
    w = ca.vertcat(*[model.sym(k) for k in noise])
    known_u = ca.vertcat(*[model.sym(v.name) for v in known]) if known else ca.SX(0, 1)
    idx = [model.output_names.index(k) for k in outs]
    sub_from = ca.vertcat(model.x, known_u, model.p, w)
    sub_to = ca.vertcat(xo, u, *[o.sym(v.name) for v in model.params],
                        ca.DM.zeros(len(noise), 1))
    fx = model.f_expl_expr
    A = ca.substitute(ca.jacobian(fx, model.x), sub_from, sub_to)
    G = ca.substitute(ca.jacobian(fx, w), sub_from, sub_to)
    C = ca.substitute(ca.jacobian(model.y[idx], model.x), sub_from, sub_to)
    D = ca.substitute(ca.jacobian(model.y[idx], known_u), sub_from, sub_to) if known else \
        ca.SX(len(outs), 0)
    if ca.depends_on(ca.vertcat(ca.vec(C), ca.vec(D)), xo):
        raise ParameterError("outputs", f"the measurements {outs} of model '{model.name}' must "
                             "be linear in the states (z = C x + D u)")
    names = model.state_names
    Psym = {}
    for i in range(n):
        for j in range(i, n):
            Psym[(i, j)] = o.state(_pname(names[i], names[j]),
                                   doc=f"covariance of the errors of {names[i]} and {names[j]}")
    P = ca.SX(n, n)
    for (i, j), sym in Psym.items():
        P[i, j] = sym
        P[j, i] = sym
    Pdot = ca.mtimes(A, P) + ca.mtimes(P, A.T) + ca.mtimes([G, ca.DM(Qc), G.T])
    dyn = {f"{names[i]}{suffix}": f[i] for i in range(n)}
    dyn.update({_pname(names[i], names[j]): Pdot[i, j] for (i, j) in Psym})
    o.set_dynamics(dyn)
    xu, Pu = _update(xo, P, y, u, C, D, r, ca.DM.ones(len(outs), 1))
    upd = {f"{names[i]}{suffix}": xu[i] for i in range(n)}
    upd.update({_pname(names[i], names[j]): Pu[i, j] for (i, j) in Psym})
    o.set_update(upd)
    return o


def kalman_start(model, xhat0, P0, suffix="_hat"):
    """Initial state of a :func:`kalman_filter_model` by name: ``{<x><suffix>: x̂₀, P_<xi>_<xj>:
    P₀[i, j]}`` for the states of ``model`` (the filtered model), P₀ symmetric PSD (nx, nx)."""
    names = model.state_names
    n = len(names)
    P0 = _check_cov(P0, n, "P0")
    x0 = model.state_vector(xhat0)
    out = {f"{k}{suffix}": float(v) for k, v in zip(names, x0)}
    out.update({_pname(names[i], names[j]): float(P0[i, j]) for i in range(n)
                for j in range(i, n)})
    return out


# --------------------------------------------------------------------------------------------
# Observability of an LTV system
# --------------------------------------------------------------------------------------------

def observability_gramian(A_of_t, C_of_t, t0, t1, steps=2000, backend="vm", cache=False):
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
    cache : bool
        Through the verified result cache (:func:`gnc_sym.resultcache.cached`, keyed on both
        Functions' serialization, the interval, ``steps`` and ``backend``): the fold is flown in
        up to 12 equal segments and the states at their ends are kept; a stored entry is used
        only when its first state is the start and its last segment and one drawn at random,
        flown again from the stored state before them, give the stored state after them bit
        for bit (the same step on the same state: the same bits as the one fold).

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
    s0 = np.concatenate([[t0], np.eye(n).ravel(order="F"), np.zeros(n * n)])
    segments = max(d for d in range(1, 13) if steps % d == 0) if cache else 1
    run = step.fold(steps // segments)
    run = ca.Function("gramian_run", [run.mx_in(0)], [run(run.mx_in(0))])
    if backend == "c":
        from .codegen import compile_function
        run = compile_function(run)
    if not cache:
        sf = np.array(run(s0)).ravel()
    else:
        from .resultcache import cached

        def fly(s):
            return np.array(run(s)).ravel()

        def compute():
            ends = [s0]
            for _ in range(segments):
                ends.append(fly(ends[-1]))
            return np.vstack(ends)

        def check(ends):
            if ends.shape != (segments + 1, s0.size) or ends[0].tobytes() != s0.tobytes():
                return False
            k = int(np.random.default_rng().integers(segments))
            return all(fly(ends[i]).tobytes() == ends[i + 1].tobytes()
                       for i in sorted({segments - 1, k}))

        sf = cached("estimation.observability_gramian",
                    {"A": A_of_t.serialize(), "C": C_of_t.serialize(), "t0": float(t0),
                     "t1": float(t1), "steps": int(steps), "backend": backend},
                    compute, check)[-1]
    W = sf[1 + n * n:].reshape(n, n, order="F")
    return 0.5 * (W + W.T)
