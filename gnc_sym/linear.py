"""Linear time-invariant systems: a thin named state-space type and the classical tests.

References: Kailath, *Linear Systems* (1980) for the PBH tests; Van Loan, "Computing integrals
involving the matrix exponential", IEEE TAC 23(3), 1978 for the noise discretisation; Fossen 2021,
Ch. 16 for integral action by state augmentation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def _2d(M, rows=None):
    M = np.atleast_2d(np.asarray(M, dtype=float))
    if rows is not None and M.shape[0] != rows and M.shape[1] == rows and M.shape[0] == 1:
        M = M.T
    return M


@dataclass
class StateSpace:
    """ẋ = A x + B u, y = C x + D u with state, input and output names (python-control's ``ss``)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray | None = None
    D: np.ndarray | None = None
    state_names: list = field(default_factory=list)
    input_names: list = field(default_factory=list)
    output_names: list = field(default_factory=list)
    dt: float | None = None  # None: continuous time
    units: dict = field(default_factory=dict)   # name -> unit of states, inputs and outputs

    def __post_init__(self):
        self.A = _2d(self.A)
        n = self.A.shape[0]
        if self.A.shape != (n, n):
            raise ValueError(f"A must be square, got shape {self.A.shape}")
        self.B = _2d(self.B, rows=n)
        if self.B.shape[0] != n:
            raise ValueError(f"B must have {n} rows, got shape {self.B.shape}")
        m = self.B.shape[1]
        self.C = np.eye(n) if self.C is None else _2d(self.C)
        if self.C.shape[1] != n:
            raise ValueError(f"C must have {n} columns, got shape {self.C.shape}")
        p = self.C.shape[0]
        self.D = np.zeros((p, m)) if self.D is None else _2d(self.D).reshape(p, m)
        self.state_names = list(self.state_names) or [f"x{i}" for i in range(n)]
        self.input_names = list(self.input_names) or [f"u{i}" for i in range(m)]
        self.output_names = list(self.output_names) or [f"y{i}" for i in range(p)]

    nx = property(lambda s: s.A.shape[0])
    nu = property(lambda s: s.B.shape[1])
    ny = property(lambda s: s.C.shape[0])

    def poles(self):
        """Eigenvalues of A."""
        return np.linalg.eigvals(self.A)

    def ctrb(self):
        """Controllability matrix :math:`[B, AB, \\dots, A^{n-1}B]`."""
        return ctrb(self.A, self.B)

    def obsv(self):
        """Observability matrix :math:`[C; CA; \\dots; CA^{n-1}]`."""
        return obsv(self.A, self.C)

    def is_controllable(self):
        """rank ctrb(A, B) = n."""
        return np.linalg.matrix_rank(self.ctrb()) == self.nx

    def is_observable(self):
        """rank obsv(A, C) = n."""
        return np.linalg.matrix_rank(self.obsv()) == self.nx

    def is_stabilisable(self):
        """PBH test: rank [λI − A, B] = n for every eigenvalue with Re λ >= 0."""
        return is_stabilisable(self.A, self.B)

    def is_detectable(self):
        """PBH test: rank [λI − A; C] = n for every eigenvalue with Re λ >= 0."""
        return is_detectable(self.A, self.C)

    def subsystem(self, states, inputs=None, outputs=None):
        """The subsystem of the named states (and inputs, outputs), in the order given.

        A_s = A[S, S], B_s = B[S, I], C_s = C[O, S], D_s = D[O, I] with S, I, O the positions of
        the names: e.g. the sway-yaw-heading part of a vessel model whose position states are
        left out (they must not feed the kept ones for the subsystem to be exact; this is not
        checked). Unknown names are refused by name.
        """
        def idx(names, known, what):
            out = []
            for n in names:
                if n not in known:
                    raise ValueError(f"subsystem: '{n}' is not a {what} (its {what}s: "
                                     f"{', '.join(known)})")
                out.append(known.index(n))
            return out

        S = idx(states, self.state_names, "state")
        I = idx(self.input_names if inputs is None else inputs, self.input_names, "input")
        O = idx(self.output_names if outputs is None else outputs, self.output_names, "output")
        return StateSpace(self.A[np.ix_(S, S)], self.B[np.ix_(S, I)], self.C[np.ix_(O, S)],
                          self.D[np.ix_(O, I)], [self.state_names[i] for i in S],
                          [self.input_names[i] for i in I], [self.output_names[i] for i in O],
                          dt=self.dt, units=dict(self.units))

    def output(self, name):
        """Row of C (and D) of a named output."""
        i = self.output_names.index(name)
        return self.C[i], self.D[i]

    def to_control(self):
        """Convert to a ``control.StateSpace`` (requires the optional python-control package)."""
        try:
            import control
        except ImportError as e:  # pragma: no cover - optional dependency
            raise ImportError("python-control is not installed: pip install control") from e
        kw = {} if self.dt is None else {"dt": self.dt}
        return control.ss(self.A, self.B, self.C, self.D, states=self.state_names,
                          inputs=self.input_names, outputs=self.output_names, **kw)

    def as_dict(self):
        """Plain lists for JSON."""
        return {"A": self.A.tolist(), "B": self.B.tolist(), "C": self.C.tolist(),
                "D": self.D.tolist(), "states": self.state_names, "inputs": self.input_names,
                "outputs": self.output_names}


def _square(A):
    """A as a square 2-D array, or a :class:`ParameterError` naming A."""
    from .errors import ParameterError

    A = _2d(A)
    if A.shape[0] != A.shape[1]:
        raise ParameterError("A", f"must be square (n x n), got shape {A.shape}")
    return A


def _pair(A, B):
    """A (square) and B (n rows; a 1 x n row taken as the column) checked, refused by name."""
    from .errors import ParameterError

    A = _square(A)
    B2 = _2d(B, rows=A.shape[0])
    if B2.shape[0] != A.shape[0]:
        raise ParameterError("B", f"must have {A.shape[0]} rows (one per state of A), got shape "
                                  f"{_2d(B).shape}")
    return A, B2


def _dual_pair(A, C):
    """A (square) and C (n columns) checked, refused by name; returns Aᵀ and Cᵀ (the dual pair)."""
    from .errors import ParameterError

    A = _square(A)
    Ct = _2d(_2d(C).T, rows=A.shape[0])
    if Ct.shape[0] != A.shape[0]:
        raise ParameterError("C", f"must have {A.shape[0]} columns (one per state of A), got "
                                  f"shape {_2d(C).shape}")
    return A.T, Ct


def _krylov(A, B):
    blocks, M = [], B
    for _ in range(A.shape[0]):
        blocks.append(M)
        M = A @ M
    return np.hstack(blocks)


def ctrb(A, B):
    """Controllability matrix :math:`\\mathcal{C} = [B, AB, \\dots, A^{n-1}B]`; (A, B) controllable iff
    :math:`\\operatorname{rank}\\mathcal{C} = n` (Kalman 1960).

    Raises :class:`~gnc_sym.errors.ParameterError` for an A that is not square or a B without
    one row per state (a 1 x n row is taken as the column of one input)."""
    return _krylov(*_pair(A, B))


def obsv(A, C):
    """Observability matrix :math:`\\mathcal{O} = [C; CA; \\dots; CA^{n-1}]`; (A, C) observable iff
    :math:`\\operatorname{rank}\\mathcal{O} = n` (Kalman 1960), the dual :math:`\\mathcal{C}(A^\\top, C^\\top)^\\top`.

    Raises :class:`~gnc_sym.errors.ParameterError` for an A that is not square or a C without
    one column per state."""
    return _krylov(*_dual_pair(A, C)).T


def _equilibrated_rank(M, rtol=1e-10):
    """Rank of M after scaling its rows, then its columns, to unit norm (zero ones left alone).

    Diagonal scaling does not change the rank, and it makes the test independent of the units of
    states and inputs (e.g. b = K/T = 1e-7 for a huge T is still a nonzero column).
    """
    M = np.array(M, dtype=complex)
    for axis in (1, 0):
        nrm = np.linalg.norm(M, axis=axis, keepdims=True)
        M = M / np.where(nrm > 0, nrm, 1.0)
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > rtol * max(s.max(initial=0.0), 1e-300)))


def _pbh(A, B, tol=1e-9):
    n = A.shape[0]
    for lam in np.linalg.eigvals(A):
        if lam.real >= -tol * max(1.0, abs(lam)):
            if _equilibrated_rank(np.hstack([lam * np.eye(n) - A, B])) < n:
                return False
    return True


def is_stabilisable(A, B):
    """(A, B) stabilisable by the PBH test: rank [λI − A, B] = n for all Re λ >= 0 (Kailath 1980)."""
    return _pbh(*_pair(A, B))


def is_detectable(A, C):
    """(A, C) detectable by the PBH test: rank [λI − A; C] = n for all Re λ >= 0 (dual of PBH)."""
    return _pbh(*_dual_pair(A, C))


def augment_integral(sys: StateSpace, output, name=None):
    """Augment with integral states ż = y_sel = C_sel x (Fossen 2021, §16.2.2, LQR with integral action).

    .. math::
        x_a = \\begin{bmatrix} z \\\\ x \\end{bmatrix}, \\quad
        A_a = \\begin{bmatrix} 0 & C_{sel} \\\\ 0 & A \\end{bmatrix}, \\quad
        B_a = \\begin{bmatrix} 0 \\\\ B \\end{bmatrix}, \\quad
        C_a = \\begin{bmatrix} 0 & C \\end{bmatrix}

    (C_a keeps the original outputs.)

    Parameters
    ----------
    sys : StateSpace
    output : str or list of str
        The outputs to integrate, by name (``sys.output_names``).
    name : str or list of str, optional
        Names of the integral states, one per output. Default ``int_<output>`` (e.g.
        ``int_psi_m``): derived from the output, so it never silently takes a name such as
        ``z``, which in Fossen's notation is also the depth of an underwater vehicle.

    Raises
    ------
    ModelError
        An unknown output (named, with the outputs there are), a name that is already a state of
        ``sys`` or given twice (naming both and the ``name=`` argument), the wrong number of
        names, an output with feedthrough (D ≠ 0).
    """
    from .errors import ModelError
    from .model import _suggest

    outs = list(output) if isinstance(output, (list, tuple)) else [output]
    idx = []
    for o in outs:
        if not isinstance(o, str):
            raise ModelError(f"augment_integral: output must be given by name (one of "
                             f"{', '.join(sys.output_names)}), got {o!r}")
        if o not in sys.output_names:
            raise ModelError(f"augment_integral: output '{o}' is not an output of the system "
                             f"(outputs: {', '.join(sys.output_names)})"
                             f"{_suggest(o, sys.output_names)}")
        idx.append(sys.output_names.index(o))
    if name is None:
        names, given = [f"int_{o}" for o in outs], False
    else:
        names, given = ([name] if isinstance(name, str) else list(name)), True
        if len(names) != len(outs):
            raise ModelError(f"augment_integral: name= gives {len(names)} names for "
                             f"{len(outs)} integrated outputs {outs}")
    for o, z in zip(outs, names):
        if not (isinstance(z, str) and z.isidentifier()):
            raise ModelError(f"augment_integral: name= {z!r} for the integral of '{o}' must be an "
                             "identifier")
        how = "name=" if given else f"the default name (int_<output>); pass name="
        if z in sys.state_names:
            raise ModelError(f"augment_integral: integral state '{z}' of output '{o}' clashes "
                             f"with the state '{z}' of the system; choose another with {how}")
        if names.count(z) > 1:
            raise ModelError(f"augment_integral: integral state '{z}' is given for two outputs; "
                             f"give distinct names with name=")
    Cs = sys.C[idx]
    if np.any(sys.D[idx] != 0):
        raise ModelError("augment_integral: the integrated output must have no feedthrough "
                         "(D = 0)")
    q, n, m = len(idx), sys.nx, sys.nu
    Aa = np.block([[np.zeros((q, q)), Cs], [np.zeros((n, q)), sys.A]])
    Ba = np.vstack([np.zeros((q, m)), sys.B])
    Ca = np.hstack([np.zeros((sys.ny, q)), sys.C])
    units = dict(sys.units)
    for o, z in zip(outs, names):           # ∫ y dt: the output's unit times s
        if units.get(o):
            units[z] = f"{units[o]} s"
    return StateSpace(Aa, Ba, Ca, sys.D.copy(), state_names=names + sys.state_names,
                      input_names=sys.input_names, output_names=sys.output_names, units=units)


def _halvings(M):
    r"""The scaling of :func:`expm_ok`'s series: the least :math:`s \ge 0` with
    :math:`\lVert M/2^s \rVert_1 \le 1/2`, the 1-norm the largest column sum of :math:`|M|`."""
    norm = float(np.abs(M).sum(axis=0).max())
    return max(0, int(math.ceil(math.log2(norm / 0.5)))) if norm > 0.5 else 0


def expm_ok(M, E, rtol=1e-12):
    r"""Whether ``E`` is :math:`e^{M}`, numpy only: against the Taylor series after scaling and
    squaring (Moler & Van Loan, SIAM Review 45, 2003, method 3),

    .. math::
        e^{M} = \left(\sum_{k=0}^{K} \frac{(M/2^s)^k}{k!}\right)^{2^s}, \qquad
        \lVert M/2^s \rVert_1 \le 1/2,

    the sum taken until its terms vanish in double precision; entries must agree to
    ``rtol (1 + max |E|)``; an M or E that is not a finite square matrix pair is "no". The check
    of a cached :func:`expm` (which must not load scipy).
    """
    M, E = np.asarray(M, dtype=float), np.asarray(E, dtype=float)
    if (M.ndim != 2 or M.shape[0] != M.shape[1] or E.shape != M.shape
            or not np.all(np.isfinite(E)) or not np.all(np.isfinite(M))):
        return False
    if not M.size:                   # e^M of a 0 x 0 M is the 0 x 0 matrix
        return True
    s = _halvings(M)
    X = M / 2.0 ** s
    T = S = np.eye(M.shape[0])
    for k in range(1, 60):
        T = T @ X / k
        S = S + T
        if not np.any(np.abs(T) > 1e-18 * np.abs(S)):
            break
    for _ in range(s):
        S = S @ S
    return bool(np.abs(S - E).max() <= rtol * (1.0 + np.abs(E).max()))


def expm(M, cache=False):
    """Matrix exponential :math:`e^{M}` (scipy ``linalg.expm``, Padé with scaling and squaring).

    ``cache=True``: through the verified result cache (:func:`gnc_sym.resultcache.cached`, keyed
    on the bytes of M and the package source); a stored value is used only when :func:`expm_ok`
    accepts it (numpy only, so that a warm ``gnc-sym solve`` imports no scipy.linalg).
    """
    M = np.array(M, dtype=float)

    def compute():
        import scipy.linalg as sla   # imported where used: a simulation start needs none

        return sla.expm(M)

    if not cache:
        return compute()
    from .resultcache import cached

    return cached("linear.expm", {"M": M}, compute, lambda E: expm_ok(M, E))


def c2d(sys: StateSpace, h, Qc=None, G=None, record=None, cache=False):
    """Zero-order-hold discretisation, with Van Loan's method for process noise.

    :math:`\\Phi = e^{A h}`, :math:`\\Gamma = \\int_0^h e^{A s} ds\\, B` (exact, via the block exponential
    of :math:`[[A, B], [0, 0]] h`). With continuous noise intensity ``Qc`` entering through ``G``
    (default I), the discrete covariance is
    :math:`Q_d = \\int_0^h e^{A s} G Q_c G^\\top e^{A^\\top s} ds` (Van Loan 1978): form
    :math:`M = [[-A, G Q_c G^\\top], [0, A^\\top]] h`, :math:`e^M = [[\\cdot, F_{12}], [0, F_{22}]]`,
    :math:`\\Phi = F_{22}^\\top`, :math:`Q_d = \\Phi F_{12}`.

    Returns the discrete StateSpace (``dt = h``), and Q_d as well when ``Qc`` is given.
    With ``record`` (a :class:`gnc_sym.derivation.Derivation`) the block exponentials and their
    results are written to it (:func:`gnc_sym.derivation.record_c2d`). ``cache=True``: the
    exponentials from the verified result cache (:func:`expm`). A ``G`` without one row per
    state, or a ``Qc`` that is not square with one row per column of ``G``, is refused
    (:class:`gnc_sym.errors.ParameterError`) before any exponential is formed.
    """
    from .errors import ParameterError

    n, m = sys.nx, sys.nu
    if Qc is not None:
        G = np.eye(n) if G is None else _2d(G, rows=n)
        if G.shape[0] != n:
            raise ParameterError("G", f"must have {n} rows (one per state), got shape {G.shape}")
        Qc = _2d(Qc)
        k = G.shape[1]
        if Qc.shape != (k, k):
            raise ParameterError("Qc", f"must be square with {k} rows and columns (one per column "
                                       f"of G), got shape {Qc.shape}")
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = sys.A, sys.B
    E = expm(M * h, cache=cache)
    Phi, Gam = E[:n, :n], E[:n, n:]
    dsys = StateSpace(Phi, Gam, sys.C.copy(), sys.D.copy(), sys.state_names, sys.input_names,
                      sys.output_names, dt=h, units=dict(sys.units))
    if Qc is None:
        if record is not None:
            from .derivation import record_c2d

            record_c2d(record, sys.A, sys.B, h, Phi, Gam)
        return dsys
    V = np.zeros((2 * n, 2 * n))
    V[:n, :n], V[:n, n:], V[n:, n:] = -sys.A, G @ Qc @ G.T, sys.A.T
    F = expm(V * h, cache=cache)
    Phi2 = F[n:, n:].T
    Qd = Phi2 @ F[:n, n:]
    if record is not None:
        from .derivation import record_c2d

        record_c2d(record, sys.A, sys.B, h, Phi, Gam, G @ Qc @ G.T, F, 0.5 * (Qd + Qd.T))
    return dsys, 0.5 * (Qd + Qd.T)
