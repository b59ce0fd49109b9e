"""Line-of-sight guidance, path errors, waypoint management and crab-angle compensation.

Vehicle independent: the functions take positions, angles and speeds, never a vehicle model. Each
one accepts numbers (returns floats) or CasADi symbols (returns CasADi expressions), so the same
code is evaluated in a Python loop, differentiated, and compiled into a generated-C simulation.

Conventions: planar NED positions (N, E) in m, angles in rad measured from North towards East;
every angle that is returned is wrapped with :func:`gnc_sym.kinematics.ssa` to [−π, π).

- :func:`path_errors`: along-track distance s, cross-track error y_e and path angle χ_p of a
  point relative to the straight segment from waypoint k to waypoint k+1 ([F21] §12.4.1, eq. 12.55);
- :func:`los_proportional`: ψ_d = atan(−K_p y_e) (exam 1e);
- :func:`los_lookahead`: χ_d = χ_p + atan(−y_e/Δ) ([F21] §12.4.2, eq. 12.64 and 12.79);
- :func:`crab_angle`, :func:`crab_angle_current`, :func:`course_to_heading`: heading command
  ψ_d = χ_d − β_c that makes good the desired course under sideslip or a current ([F21] §12.4.2
  and §2.5 on course, heading and crab angle);
- :class:`WaypointManager`: straight-line segments between waypoints, switched inside a circle of
  acceptance ([F21] §12.4.1, eq. 12.54) or, as an option, by the along-track test s ≥ L_k − R.
  Its state (the active waypoint index) is explicit, so it can be part of a simulated state
  vector; the switch is written with branch-free CasADi operations and runs in generated C;
- fixed-wing path following and management ([BM12] ch. 10, 11): :func:`straight_line_follower`
  (χ_∞, k_path), :func:`orbit_follower` (ρ, λ, k_orbit), :func:`min_turn_radius`,
  :func:`dubins` (the shortest of the six Dubins paths with its switching half-planes) and
  :class:`PathManager` (fillets or Dubins paths, half-plane switching, as a guidance Model).

Reference
---------
[F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley
2021, Ch. 12 (guidance systems).
[BM12] R. W. Beard & T. W. McLain, *Small Unmanned Aircraft*, Princeton 2012, ch. 10 (path
following), ch. 11 (path manager: fillets, Dubins paths).
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .errors import GncError, ParameterError
from .kinematics import ssa
from .model import check_value

__all__ = ["path_errors", "los_proportional", "los_lookahead", "crab_angle", "crab_angle_current",
           "course_to_heading", "WaypointManager", "min_turn_radius", "straight_line_follower",
           "orbit_follower", "DubinsPath", "dubins", "PathManager"]

_SYM = (ca.SX, ca.MX)


def _is_sym(*args):
    return any(isinstance(a, _SYM) for a in args)


def _f(x):
    """Python float of a number (0-d array, numpy scalar)."""
    return float(np.asarray(x, dtype=float))


def path_errors(N, E, wp_k, wp_k1):
    """Along-track distance, cross-track error and path angle relative to a straight segment.

    :math:`\\chi_p = \\operatorname{atan2}(E_{k+1} - E_k, N_{k+1} - N_k)` and, rotating the position into the path frame
    ([F21] §12.4.1, eq. 12.55),

    s   =  (N − N_k) cos χ_p + (E − E_k) sin χ_p     (along track, from waypoint k),
    y_e = −(N − N_k) sin χ_p + (E − E_k) cos χ_p     (cross track, positive to starboard).

    Parameters
    ----------
    N, E : float, numpy array or casadi symbol
        Position (m); arrays broadcast (a whole trajectory at once).
    wp_k, wp_k1 : sequence of two floats (or arrays) or casadi symbols
        Previous waypoint :math:`(N_k, E_k)` and active waypoint :math:`(N_{k+1}, E_{k+1})` (m).

    Returns
    -------
    s, y_e, chi_p : (m, m, rad)
    """
    Nk, Ek = wp_k[0], wp_k[1]
    Nk1, Ek1 = wp_k1[0], wp_k1[1]
    if _is_sym(N, E, Nk, Ek, Nk1, Ek1):
        chi_p = ca.atan2(Ek1 - Ek, Nk1 - Nk)
        c, s_ = ca.cos(chi_p), ca.sin(chi_p)
    else:
        N, E, Nk, Ek, Nk1, Ek1 = (np.asarray(v, dtype=float) for v in (N, E, Nk, Ek, Nk1, Ek1))
        if np.any((Nk1 == Nk) & (Ek1 == Ek)):
            raise GncError("path_errors: the two waypoints coincide, the path angle is undefined")
        chi_p = np.arctan2(Ek1 - Ek, Nk1 - Nk)
        c, s_ = np.cos(chi_p), np.sin(chi_p)
    dN, dE = N - Nk, E - Ek
    s, y_e = dN * c + dE * s_, -dN * s_ + dE * c
    if isinstance(s, np.ndarray) and s.ndim == 0:  # plain numbers in, plain floats out
        return float(s), float(y_e), float(chi_p)
    return s, y_e, chi_p


def los_proportional(y_e, Kp_los):
    """Proportional LOS law ψ_d = atan(−K_p y_e) (exam 1e; [F21] §12.4.2 with K_p = 1/Δ).

    Parameters
    ----------
    y_e : float or casadi symbol
        Cross-track error (m) relative to a path along the x-axis (χ_p = 0).
    Kp_los : float or casadi symbol
        LOS gain K_p (1/m), > 0 for a stable loop (named ``Kp_los`` throughout gnc_sym, so that
        it is never confused with the heading autopilot's ``Kp``).

    Returns
    -------
    psi_d : desired heading (rad), in (−π/2, π/2).
    """
    if _is_sym(y_e, Kp_los):
        return ca.atan(-Kp_los * y_e)
    return math.atan(-_f(Kp_los) * _f(y_e))


def los_lookahead(y_e, chi_p, Delta):
    """Lookahead-based LOS steering χ_d = ssa(χ_p + χ_r(y_e)), χ_r = atan(−y_e/Δ).

    [F21] §12.4.2, eq. 12.64 (χ_d = χ_p + χ_r) and eq. 12.79 (χ_r = atan(−y_e/Δ)); the exam's 1h
    form χ_d(y_e) = χ_p + χ_r(y_e). Without sideslip or current the course equals the heading
    and ψ_d = χ_d; otherwise use :func:`course_to_heading`.

    Parameters
    ----------
    y_e : float or casadi symbol
        Cross-track error (m), from :func:`path_errors`.
    chi_p : float or casadi symbol
        Path-tangential angle (rad).
    Delta : float or casadi symbol
        Lookahead distance Δ (m), > 0.

    Returns
    -------
    chi_d : desired course (rad), wrapped to [−π, π).
    """
    if _is_sym(y_e, chi_p, Delta):
        return ssa(chi_p + ca.atan(-y_e / Delta))
    Delta = check_value("Delta", Delta, "positive")
    return ssa(_f(chi_p) + math.atan(-_f(y_e) / Delta))


def crab_angle(u, v):
    """Crab (sideslip) angle β_c = atan2(v, u) from body-fixed velocities (m/s) ([F21] §2.5.1).

    Course and heading differ by it: χ = ψ + β_c.
    """
    if _is_sym(u, v):
        return ca.atan2(v, u)
    return math.atan2(_f(v), _f(u))


def crab_angle_current(chi_d, U_r, V_N, V_E):
    """Crab angle that makes good the course χ_d through a current (V_N, V_E) at water speed U_r.

    Ground velocity U_r [cos ψ, sin ψ] + [V_N, V_E] must point along χ_d, so its component
    across χ_d vanishes: U_r sin(ψ − χ_d) + V_⊥ = 0 with V_⊥ = −V_N sin χ_d + V_E cos χ_d, giving

    β_c = χ − ψ = asin(V_⊥ / U_r)   ([F21] §12.4.2, crab-angle compensation; exam 1h).

    Parameters
    ----------
    chi_d : desired course (rad); U_r : speed through the water (m/s), > 0;
    V_N, V_E : current velocity in NED (m/s).

    Returns
    -------
    beta_c : crab angle (rad). Numeric input with |V_⊥| >= U_r (the cross current is too strong to
    hold the course) or with U_r cos β_c + V_∥ <= 0 (the current along −χ_d is stronger than the
    vessel's speed along the course: ground velocity backwards) raises :class:`GncError`.
    """
    if _is_sym(chi_d, U_r, V_N, V_E):
        return ca.asin((-V_N * ca.sin(chi_d) + V_E * ca.cos(chi_d)) / U_r)
    U_r = check_value("U_r", U_r, "positive")
    v_perp = -_f(V_N) * math.sin(_f(chi_d)) + _f(V_E) * math.cos(_f(chi_d))
    if abs(v_perp) >= U_r:
        raise GncError(f"crab_angle_current: cross current {abs(v_perp):.6g} m/s is not below "
                       f"the speed through the water U_r = {U_r:.6g} m/s; the course cannot be held")
    beta = math.asin(v_perp / U_r)
    # along χ_d the ground speed is U_r cos β + V_∥; it must be positive, or the vessel is set
    # backwards along the course although it points the right way
    v_par = _f(V_N) * math.cos(_f(chi_d)) + _f(V_E) * math.sin(_f(chi_d))
    if U_r * math.cos(beta) + v_par <= 0:
        raise GncError(f"crab_angle_current: the current against the course ({-v_par:.6g} m/s) is "
                       f"not below U_r cos(beta) = {U_r * math.cos(beta):.6g} m/s; the ground velocity "
                       "points backwards and the course cannot be made good")
    return beta


def course_to_heading(chi_d, beta_c):
    """Heading command ψ_d = ssa(χ_d − β_c) that gives course χ_d with crab angle β_c (rad).

    [F21] §12.4.2: ψ_d = χ_d − β_c, with β_c from :func:`crab_angle` or :func:`crab_angle_current`.
    """
    return ssa(chi_d - beta_c)


class WaypointManager:
    """Straight-line path through waypoints with circle-of-acceptance switching ([F21] §12.4.1).

    The guidance state is one number, the index ``k`` of the *active* waypoint (the one the
    vehicle heads for); the segment followed is from waypoint ``k − 1`` to waypoint ``k``. The
    switch to the next waypoint happens when

    - ``switching="circle"``: (N_k − N)² + (E_k − E)² ≤ R²   ([F21] eq. 12.54, exam 1h);
    - ``switching="along_track"``: s ≥ L_k − R, with s from :func:`path_errors` and L_k the leg
      length (the vehicle has passed the normal to the path at distance R before the waypoint);
    - ``switching="both"``: either test (the along-track one as a fallback for a vehicle that
      misses the circle, ERRATA 11).

    With ``cyclic=True`` the path closes (after the last waypoint comes waypoint 0 and the leg
    from the last to the first counts); otherwise reaching the last waypoint sets ``k = n``
    ("finished") and the last leg stays active. Start with ``k = 1`` (heading for waypoint 1).

    Every method takes numbers (Python loop) or CasADi symbols (the table lookups are then sums
    of ``(k == j) * value``: branch-free, exact for integer-valued k, compiled into plain C).

    Parameters
    ----------
    waypoints : array_like, shape (n, 2)
        (N, E) of the waypoints (m), n >= 2, consecutive ones distinct.
    acceptance_radius : float
        R (m), > 0 and shorter than every leg.
    cyclic : bool
        Visit the waypoints cyclically.
    switching : {"circle", "along_track", "both"}
    name : str
        Parameter name used in error messages (e.g. ``"R"`` for a ``--set R=...`` option).

    Raises
    ------
    ParameterError
        R is not positive, or not shorter than every leg (names the shortest leg).
    """

    def __init__(self, waypoints, acceptance_radius, cyclic=False, switching="circle",
                 name="R"):
        wp = np.asarray(waypoints, dtype=float)
        if wp.ndim != 2 or wp.shape[1] != 2 or wp.shape[0] < 2:
            raise ParameterError("waypoints", "must be a list of at least two (N, E) pairs",
                                 wp.tolist())
        if not np.all(np.isfinite(wp)):
            raise ParameterError("waypoints", "must be finite numbers", wp.tolist())
        if switching not in ("circle", "along_track", "both"):
            raise ParameterError("switching", "must be 'circle', 'along_track' or 'both'",
                                 switching)
        self.waypoints = wp
        self.n = wp.shape[0]
        self.cyclic = bool(cyclic)
        self.switching = switching
        ends = np.roll(wp, -1, axis=0) if self.cyclic else wp[1:]
        self.legs = np.hypot(*(ends - wp[: len(ends)]).T)
        for i, L in enumerate(self.legs):
            if L == 0:
                raise ParameterError("waypoints", f"waypoints {i} and {(i + 1) % self.n} coincide")
        R = check_value(name, acceptance_radius, "positive")
        i_min = int(np.argmin(self.legs))
        if not R < self.legs[i_min]:
            raise ParameterError(
                name, f"must be shorter than every leg (the shortest leg, waypoint {i_min} to "
                      f"{(i_min + 1) % self.n}, is {self.legs[i_min]:.6g} m)", R)
        self.R = R

    # ------------------------------------------------------------------ lookups
    def _indices(self, k):
        """(previous, active) waypoint indices for state k (numbers or CasADi expressions)."""
        n = self.n
        if _is_sym(k):
            if self.cyclic:
                return k - 1 + n * (k == 0), k
            act = ca.fmin(ca.fmax(k, 1), n - 1)
            return act - 1, act
        k = int(round(_f(k)))
        if self.cyclic:
            k %= n
            return (k - 1) % n, k
        act = min(max(k, 1), n - 1)
        return act - 1, act

    def _lookup(self, idx):
        if _is_sym(idx):
            N = sum((idx == j) * self.waypoints[j, 0] for j in range(self.n))
            E = sum((idx == j) * self.waypoints[j, 1] for j in range(self.n))
            return ca.vertcat(N, E)
        return self.waypoints[int(idx)].copy()

    def segment_frame(self, k):
        """(N_k, E_k, χ_p, cos χ_p, sin χ_p) of the segment active in state k.

        :math:`\\chi_p = \\operatorname{atan2}(E_{k+1} - E_k, N_{k+1} - N_k)` of every segment is computed once (``math``, the
        C library's functions); for CasADi k the five values are looked up with one set of
        branch-free indicators (k == j), so the frame costs a few multiply-adds per step.
        """
        n = self.n
        rows = []
        for act in range(n):
            prev = (act - 1) % n
            a, b = self.waypoints[prev], self.waypoints[act]
            chi = math.atan2(b[1] - a[1], b[0] - a[0])
            rows.append((a[0], a[1], chi, math.cos(chi), math.sin(chi)))
        table = np.array(rows)       # row 0 is used by a cyclic path only (act >= 1 otherwise)
        _prev, act = self._indices(k)
        if _is_sym(act):
            ind = [act == j for j in range(n)]
            return tuple(sum(ind[j] * table[j, c] for j in range(n)) for c in range(5))
        return tuple(float(v) for v in table[int(act)])

    def segment(self, k):
        """The segment of state k: (wp_prev, wp_active), each (N, E) (m)."""
        i_prev, i_act = self._indices(k)
        return self._lookup(i_prev), self._lookup(i_act)

    def errors(self, k, N, E):
        """(s, y_e, χ_p, L_k) of position (N, E) along the active segment; see :func:`path_errors`."""
        a, b = self.segment(k)
        s, y_e, chi_p = path_errors(N, E, a, b)
        if _is_sym(k, N, E):
            L = ca.sqrt((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2)
        else:
            L = math.hypot(b[0] - a[0], b[1] - a[1])
        return s, y_e, chi_p, L

    # ------------------------------------------------------------------ switching
    def reached(self, k, N, E, R=None):
        """Switching test for state k at (N, E): 1 when the active waypoint counts as reached.

        ``R`` (m) replaces the manager's radius, e.g. a CasADi parameter of a compiled loop.
        """
        a, b = self.segment(k)
        R = self.R if R is None else R
        sym = _is_sym(k, N, E, R)
        tests = []
        if self.switching in ("circle", "both"):
            tests.append((b[0] - N) ** 2 + (b[1] - E) ** 2 <= R ** 2)
        if self.switching in ("along_track", "both"):
            s, _y, _c, L = self.errors(k, N, E)
            tests.append(s >= L - R)
        if sym:
            hit = tests[0] if len(tests) == 1 else ca.logic_or(tests[0], tests[1])
            if not self.cyclic:
                hit = ca.logic_and(hit, k <= self.n - 1)
            return hit
        hit = any(bool(t) for t in tests)
        if not self.cyclic:
            hit = hit and int(round(_f(k))) <= self.n - 1
        return 1.0 if hit else 0.0

    def update(self, k, N, E, R=None):
        """Next guidance state: k advanced by one when :meth:`reached` (cyclic: modulo n).

        k⁺ = k + hit (non-cyclic, up to n = finished); k⁺ = (k + hit) mod n (cyclic), written
        as k + hit − n·(k + hit == n) so that it stays branch-free for CasADi.
        """
        hit = self.reached(k, N, E, R)
        if _is_sym(k, N, E, R):
            kk = k + hit
            return kk - self.n * (kk == self.n) if self.cyclic else kk
        kk = int(round(_f(k))) + int(hit)
        return float(kk % self.n if self.cyclic else kk)

    def los_model(self, Delta=100.0, name="los_guidance", state="waypoint"):
        """Waypoint switching and lookahead LOS as a guidance Model ([F21] §12.4.1-12.4.2).

        State ``waypoint`` (the active index k, k̇ = 0) with the discrete update
        k⁺ = :meth:`update` (k, N, E) at the start of each step (circle of acceptance R); outputs
        the cross-track error y_e and path angle χ_p of the active segment
        (:func:`path_errors`) and ψ_d = χ_p + atan(−y_e/Δ) (:func:`los_lookahead`). The
        waypoints are part of the structure; Δ and R are parameters (R defaults to this
        manager's radius, which was checked shorter than every leg).

        Returns
        -------
        gnc_sym.model.Model
            state ``waypoint``; inputs ``N``, ``E`` (m); parameters ``Delta`` (m, > 0), ``R``
            (m, > 0); outputs ``psi_d`` (rad), ``y_e`` (m), ``chi_p`` (rad).
        """
        from .model import Model

        m = Model(name, description="circle-of-acceptance switching and lookahead LOS")
        k = m.state(state, doc="index of the active waypoint")
        N, E = m.input("N", unit="m"), m.input("E", unit="m")
        D = m.param("Delta", Delta, unit="m", domain="positive", doc="LOS lookahead distance")
        R = m.param("R", self.R, unit="m", domain="positive", doc="circle-of-acceptance radius")
        m.set_dynamics({state: 0})
        m.set_update({state: self.update(k, N, E, R)})
        # the path frame of the active segment from tables made once (the waypoints are part of
        # the structure): (N_k, E_k, χ_p, cos χ_p, sin χ_p) by the active index, so a step
        # computes no atan2/sin/cos of constants; y_e as in path_errors ([F21] eq. 12.55)
        Nk, Ek, chi_p, c, s_ = self.segment_frame(k)
        y_e = -(N - Nk) * s_ + (E - Ek) * c
        m.output("psi_d", los_lookahead(y_e, chi_p, D), unit="rad")
        m.output("y_e", y_e, unit="m")
        m.output("chi_p", chi_p, unit="rad")
        return m

    def update_function(self, name="waypoint_update"):
        """The switch as a CasADi Function ``(k, N, E) -> k_next`` (SX, code-generable)."""
        k, N, E = ca.SX.sym("k"), ca.SX.sym("N"), ca.SX.sym("E")
        return ca.Function(name, [k, N, E], [self.update(k, N, E)], ["k", "N", "E"], ["k_next"])

    def finished(self, k):
        """True when a non-cyclic path is completed (k = n); never for a cyclic one."""
        return (not self.cyclic) and int(round(_f(k))) >= self.n

    def __repr__(self):
        return (f"WaypointManager(n={self.n}, R={self.R:g}, cyclic={self.cyclic}, "
                f"switching={self.switching!r})")


# ------------------------------------------------------------------------------------------------
# fixed-wing path following ([BM12] ch. 10) and path management ([BM12] ch. 11)
# ------------------------------------------------------------------------------------------------

def min_turn_radius(Vg, phi_max, g=9.81):
    r"""Smallest coordinated-turn radius at bank limit φ_max: :math:`R_{min} = V_g^2/(g\tan\phi_{max})`.

    [BM12] §11.2 (eq. 9.14 of the coordinated turn). ``Vg`` (m/s) > 0, 0 < φ_max < π/2 (rad).
    """
    Vg = check_value("Vg", Vg, "positive")
    phi_max = check_value("phi_max", phi_max, "positive")
    if not phi_max < math.pi / 2:
        raise ParameterError("phi_max", "must be below pi/2 rad (a bank of 90 deg or more gives "
                                        "no finite turn radius)", phi_max)
    return Vg ** 2 / (check_value("g", g, "positive") * math.tan(phi_max))


def _check_radius(R, Vg, phi_max, g, name="R"):
    R = check_value(name, R, "positive")
    if Vg is not None and phi_max is not None:
        Rm = min_turn_radius(Vg, phi_max, g)
        if R < Rm:
            raise ParameterError(name, f"must be >= the turn radius the roll limit allows, "
                                       f"Vg^2/(g tan phi_max) = {Rm:.6g} m", R)
    return R


def _unwrap_near(angle, ref):
    """angle + 2πm closest to ref (the book's 'unwrapped near χ'), numbers or CasADi."""
    return ref + ssa(angle - ref)


def straight_line_follower(p, chi, r, q, chi_inf, k_path):
    r"""Straight-line path following ([BM12] §10.1, eqs. 10.1–10.8) in NED.

    With :math:`\chi_q = \operatorname{atan2}(q_e, q_n)` unwrapped to within π of χ,

    .. math::

        e_{py} = -\sin\chi_q (p_n - r_n) + \cos\chi_q (p_e - r_e),\quad
        \chi_c = \chi_q - \chi_\infty \tfrac{2}{\pi}\arctan(k_{path}\, e_{py}),

        h_c = -r_d - \sqrt{s_n^2 + s_e^2}\,\frac{q_d}{\sqrt{q_n^2 + q_e^2}},\quad
        s = e_p - (e_p\cdot n)\,n,\ n = \frac{q\times k}{\|q\times k\|},\ e_p = p - r

    (k the down unit vector). Converges to the line for any start when
    :math:`0 < \chi_\infty \le \pi/2` and :math:`k_{path} > 0` ([BM12] Theorem 10.1: the
    Lyapunov function e_py²/2 decreases along the vector field).

    Parameters
    ----------
    p : sequence of 3 (p_n, p_e, p_d) (m), numbers or CasADi
    chi : course (rad)
    r, q : the line's origin (m) and direction (any length, not vertical)
    chi_inf : approach angle χ_∞ (rad), in (0, π/2]
    k_path : gain (1/m), > 0

    Returns
    -------
    chi_c, h_c, e_py : course command (rad), altitude command (m), cross-track error (m)
    """
    sym = _is_sym(*p, chi, *r, *q, chi_inf, k_path)
    if not sym:
        chi_inf = check_value("chi_inf", chi_inf, "positive")
        if chi_inf > math.pi / 2:
            raise ParameterError("chi_inf", "must be in (0, pi/2] for the straight-line "
                                            "follower to converge", chi_inf)
        k_path = check_value("k_path", k_path, "positive")
        if math.hypot(_f(q[0]), _f(q[1])) == 0:
            raise ParameterError("q", "must have a horizontal component (a vertical line has no "
                                      "course)", [float(v) for v in q])
    L = ca if sym else math
    chi_q = _unwrap_near(L.atan2(q[1], q[0]), chi)
    en, ee, ed = p[0] - r[0], p[1] - r[1], p[2] - r[2]
    e_py = -L.sin(chi_q) * en + L.cos(chi_q) * ee
    chi_c = chi_q - chi_inf * 2 / math.pi * L.atan(k_path * e_py)
    # n = q x k / |q x k| with k = (0, 0, 1): n = (q_e, -q_n, 0)/|q_h|
    qh = L.sqrt(q[0] ** 2 + q[1] ** 2)
    nn, ne = q[1] / qh, -q[0] / qh
    dot = en * nn + ee * ne
    sn, se = en - dot * nn, ee - dot * ne
    h_c = -r[2] - L.sqrt(sn ** 2 + se ** 2) * q[2] / qh
    return chi_c, h_c, e_py


def orbit_follower(p, chi, c, rho, lam, k_orbit):
    r"""Orbit following ([BM12] §10.2, eqs. 10.9–10.14) in NED.

    With :math:`d = \|p - c\|` (horizontal) and :math:`\varphi = \operatorname{atan2}(p_e - c_e,
    p_n - c_n)` unwrapped to within π of χ,

    .. math::

        \chi_c = \varphi + \lambda\left(\frac{\pi}{2} + \arctan\left(k_{orbit}\frac{d - \rho}
        {\rho}\right)\right),\quad h_c = -c_d,

    λ = +1 clockwise, −1 counter-clockwise. Converges to the orbit from any d > 0 for
    :math:`k_{orbit} > 0`, ρ > 0 ([BM12] Theorem 10.2).

    Returns
    -------
    chi_c, h_c, d_err : course (rad), altitude (m), radial error d − ρ (m)
    """
    sym = _is_sym(*p, chi, *c, rho, lam, k_orbit)
    if not sym:
        rho = check_value("rho", rho, "positive")
        k_orbit = check_value("k_orbit", k_orbit, "positive")
        lam = check_value("lam", lam, "nonzero")
        if lam not in (1.0, -1.0):
            raise ParameterError("lam", "must be +1 (clockwise) or -1 (counter-clockwise)", lam)
    L = ca if sym else math
    d = L.sqrt((p[0] - c[0]) ** 2 + (p[1] - c[1]) ** 2)
    varphi = _unwrap_near(L.atan2(p[1] - c[1], p[0] - c[0]), chi)
    chi_c = varphi + lam * (math.pi / 2 + L.atan(k_orbit * (d - rho) / rho))
    return chi_c, -c[2], d - rho


# ----------------------------------------------------------------------------- Dubins paths
def _mod2pi(a):
    return a % (2 * math.pi)


def _heading(v):
    return math.atan2(v[1], v[0])


def _circle(p, chi, lam, R):
    """Centre of the turn circle of direction lam (+1 right/clockwise, −1 left) through p."""
    return p + lam * R * np.array([-math.sin(chi), math.cos(chi)])


def _arc(chi1, chi2, lam, R):
    """Arc length of a turn of direction lam from course chi1 to chi2."""
    return R * _mod2pi(lam * (chi2 - chi1))


def _dir(chi):
    return np.array([math.cos(chi), math.sin(chi)])


class DubinsPath:
    """A Dubins path (turn – straight or turn – turn) between two oriented points ([BM12] §11.2).

    Attributes
    ----------
    type : str
        ``"RSR"``, ``"RSL"``, ``"LSR"``, ``"LSL"``, ``"RLR"`` or ``"LRL"`` (R: clockwise, seen
        from above in NED).
    length : float
        Total length (m).
    segments : list of (kind, length, centre or None, direction or None)
        Each piece: ``"R"``/``"L"`` with its circle centre (N, E) and λ = ±1, or ``"S"``.
    half_planes : list of (z, n)
        The switching half-planes H(z, n) = {p : (p − z)·n ≥ 0} at the end of each piece
        (the last one at p_e, n along χ_e), as 3-vectors (N, E, D) at the start's depth.
    c_s, lam_s, c_e, lam_e :
        Start and end circles and directions (the book's names); for CCC also ``c_m``.
    """

    def __init__(self, kind, length, segments, half_planes, R, **circles):
        self.type, self.length, self.segments = kind, float(length), segments
        self.half_planes, self.R = half_planes, R
        for k, v in circles.items():
            setattr(self, k, v)

    def as_dict(self):
        """JSON-ready: type, length, R, segments (kind, length), half_planes (z, n)."""
        return {"type": self.type, "length": self.length, "R": self.R,
                "segments": [{"kind": k, "length": L} for k, L, *_r in self.segments],
                "half_planes": [{"z": z.tolist(), "n": n.tolist()} for z, n in self.half_planes]}

    def sample(self, ds=1.0):
        """Points (N, E) along the path every ``ds`` metres (for plots and tests): the start,
        then ceil(L/ds) evenly spaced points of each segment of length L (none for a
        zero-length one, so no point is repeated)."""
        pts, p, chi = [], self._p0.copy(), self._chi0
        for kind, L, c, lam in self.segments:
            n = int(math.ceil(L / ds))
            for i in range(1, n + 1):
                s = L * i / n
                if kind == "S":
                    pts.append(p + s * _dir(chi))
                else:
                    ang = chi + lam * s / self.R
                    pts.append(c - lam * self.R * np.array([-math.sin(ang), math.cos(ang)]))
            if kind == "S":
                p = p + L * _dir(chi)
            else:
                chi = chi + lam * L / self.R
                p = c - lam * self.R * np.array([-math.sin(chi), math.cos(chi)])
        return np.vstack([self._p0] + pts)

    def __repr__(self):
        return f"DubinsPath(type={self.type!r}, length={self.length:.6g}, R={self.R:g})"


def dubins(p_s, chi_s, p_e, chi_e, R, Vg=None, phi_max=None, g=9.81):
    r"""The shortest Dubins path from (p_s, χ_s) to (p_e, χ_e) with turn radius R ([BM12] §11.2).

    All six candidates are formed ([BM12] eqs. 11.9–11.12 for CSC; Dubins 1957 for CCC) and the
    shortest is returned. With circles :math:`c = p + \lambda R(-\sin\chi, \cos\chi)`
    (λ = +1 right, −1 left), ℓ the centre distance and ϑ the angle of the line from c_s to c_e:

    - RSR, LSL: the tangent runs parallel to c_e − c_s, course ϑ, straight length ℓ;
    - RSL: course :math:`\vartheta + \arcsin(2R/\ell)`, LSR: :math:`\vartheta - \arcsin(2R/\ell)`,
      straight length :math:`\sqrt{\ell^2 - 4R^2}` (ℓ ≥ 2R);
    - RLR, LRL: a middle circle of the other direction tangent to both (ℓ ≤ 4R), either of its
      two positions;

    each arc of direction λ from course χ_1 to χ_2 has length :math:`R\,((\lambda(\chi_2 -
    \chi_1)) \bmod 2\pi)`.

    Parameters
    ----------
    p_s, p_e : sequence of 2 or 3 floats
        Start and end positions (N, E[, D]) (m); the path is horizontal, at the start's depth.
    chi_s, chi_e : float
        Start and end courses (rad, from North towards East).
    R : float
        Turn radius (m), > 0.
    Vg, phi_max, g : float, optional
        When both Vg and φ_max are given, R below V_g²/(g tan φ_max) is refused.

    Returns
    -------
    DubinsPath

    Raises
    ------
    ParameterError
        Non-finite input, R not positive or below the roll-limit radius.
    """
    R = _check_radius(R, Vg, phi_max, g)
    ps, pe = (np.asarray(v, dtype=float).ravel() for v in (p_s, p_e))
    for nm, v in (("p_s", ps), ("p_e", pe)):
        if v.size not in (2, 3) or not np.all(np.isfinite(v)):
            raise ParameterError(nm, "must be 2 or 3 finite numbers (N, E[, D]) in m", v.tolist())
    chi_s, chi_e = check_value("chi_s", chi_s), check_value("chi_e", chi_e)
    depth = float(ps[2]) if ps.size == 3 else 0.0
    a, b = ps[:2], pe[:2]

    def z3(v):
        return np.array([v[0], v[1], depth])

    cands = []
    for ls in (1, -1):
        for le in (1, -1):
            cs, ce = _circle(a, chi_s, ls, R), _circle(b, chi_e, le, R)
            dv = ce - cs
            ell = float(np.hypot(*dv))
            th = _heading(dv) if ell > 0 else chi_s
            kind = ("R" if ls > 0 else "L") + "S" + ("R" if le > 0 else "L")
            if ls == le:
                psi, L = th, ell
            elif ell >= 2 * R:
                psi = th + ls * math.asin(2 * R / ell)
                L = math.sqrt(max(ell ** 2 - 4 * R ** 2, 0.0))
            else:
                continue
            # tangent points: on a circle of direction lam at course psi, p = c - lam R n(psi)
            t1 = cs - ls * R * np.array([-math.sin(psi), math.cos(psi)])
            t2 = ce - le * R * np.array([-math.sin(psi), math.cos(psi)])
            a1, a2 = _arc(chi_s, psi, ls, R), _arc(psi, chi_e, le, R)
            segs = [(kind[0], a1, cs, ls), ("S", L, None, None), (kind[2], a2, ce, le)]
            hp = [(z3(t1), np.append(_dir(psi), 0.0)), (z3(t2), np.append(_dir(psi), 0.0)),
                  (z3(b), np.append(_dir(chi_e), 0.0))]
            cands.append((a1 + L + a2, kind, segs, hp, dict(c_s=cs, lam_s=ls, c_e=ce, lam_e=le)))
        # CCC: both end circles of direction ls, the middle one of -ls
        cs, ce = _circle(a, chi_s, ls, R), _circle(b, chi_e, ls, R)
        dv = ce - cs
        ell = float(np.hypot(*dv))
        if ell <= 4 * R:
            mid = (cs + ce) / 2
            hgt = math.sqrt(max(4 * R ** 2 - ell ** 2 / 4, 0.0))
            perp = np.array([-dv[1], dv[0]]) / ell if ell > 0 else np.array([1.0, 0.0])
            for sgn in (1, -1):
                cm = mid + sgn * hgt * perp
                q1, q2 = (cs + cm) / 2, (cm + ce) / 2
                # course at a point p of a circle of direction lam: p - c = -lam R n(chi)
                chi1 = _heading(q1 - cs) + ls * math.pi / 2
                chi2 = _heading(q2 - ce) + ls * math.pi / 2
                a1, a2, a3 = (_arc(chi_s, chi1, ls, R), _arc(chi1, chi2, -ls, R),
                              _arc(chi2, chi_e, ls, R))
                kind = "RLR" if ls > 0 else "LRL"
                segs = [(kind[0], a1, cs, ls), (kind[1], a2, cm, -ls), (kind[2], a3, ce, ls)]
                hp = [(z3(q1), np.append(_dir(chi1), 0.0)), (z3(q2), np.append(_dir(chi2), 0.0)),
                      (z3(b), np.append(_dir(chi_e), 0.0))]
                cands.append((a1 + a2 + a3, kind, segs, hp,
                              dict(c_s=cs, lam_s=ls, c_m=cm, c_e=ce, lam_e=ls)))
    best = min(cands, key=lambda c: c[0])
    path = DubinsPath(best[1], best[0], best[2], best[3], R, **best[4])
    path._p0, path._chi0 = a.copy(), chi_s
    return path


# ----------------------------------------------------------------------------- path manager
class PathManager:
    """A path of straight lines and orbits with half-plane switching ([BM12] ch. 11).

    Built from waypoints with fillets (:meth:`fillets`, [BM12] §11.1, Algorithm 6) or from
    oriented waypoints joined by Dubins paths (:meth:`dubins_path`, §11.2, Algorithm 8). Each
    segment is a straight line (origin r, unit direction q) or an orbit (centre c, radius ρ,
    direction λ = ±1) with the half-plane H(z, n) = {p : (p − z)·n ≥ 0} whose entry ends it.

    :meth:`follower_model` turns it into a guidance :class:`~gnc_sym.model.Model`: the active
    segment index is a state with a discrete update (the half-plane test), and the course and
    altitude commands come from :func:`straight_line_follower` or :func:`orbit_follower` of the
    active segment, looked up branch-free so that the whole manager compiles to plain C.

    Attributes
    ----------
    segments : list of dict
        ``{"kind": "line", "r", "q", "z", "n"}`` or ``{"kind": "orbit", "c", "rho", "lam",
        "z", "n"}`` (3-vectors N, E, D in m).
    """

    def __init__(self, segments, R):
        self.segments, self.R = segments, R

    # ------------------------------------------------------------------ construction
    @staticmethod
    def _points(waypoints, n_min=3):
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[1] not in (2, 3) or w.shape[0] < n_min:
            raise ParameterError("waypoints", f"must be at least {n_min} points (N, E[, D])",
                                 np.asarray(waypoints).tolist())
        if not np.all(np.isfinite(w)):
            raise ParameterError("waypoints", "must be finite numbers", w.tolist())
        if w.shape[1] == 2:
            w = np.hstack([w, np.zeros((w.shape[0], 1))])
        return w

    @classmethod
    def fillets(cls, waypoints, R, Vg=None, phi_max=None, g=9.81):
        r"""Waypoint path with a fillet of radius R at every interior waypoint ([BM12] §11.1).

        At waypoint w_i with incoming and outgoing unit directions :math:`q_{i-1}`, :math:`q_i` and the angle
        :math:`\varrho = \arccos(-q_{i-1}^T q_i)` between the legs, the fillet circle has centre
        :math:`c = w_i - \frac{R}{\sin(\varrho/2)}\frac{q_{i-1} - q_i}{\|q_{i-1} - q_i\|}` and
        direction :math:`\lambda = \operatorname{sign}(q_{i-1,n} q_{i,e} - q_{i-1,e} q_{i,n})`;
        the line ends at :math:`H(w_i - \frac{R}{\tan(\varrho/2)} q_{i-1}, q_{i-1})` and the orbit at
        :math:`H(w_i + \frac{R}{\tan(\varrho/2)} q_i, q_i)`. The path ends on the last leg.

        Raises
        ------
        ParameterError
            Fewer than 3 waypoints, two consecutive ones equal or a leg reversing on itself, R not
            positive or below the roll-limit radius (with Vg, φ_max), or waypoints closer than
            the fillets allow (the tangent lengths R/tan(ϱ/2) at both ends of a leg exceed it).
        """
        R = _check_radius(R, Vg, phi_max, g)
        w = cls._points(waypoints)
        q = []
        for i in range(len(w) - 1):
            d = w[i + 1] - w[i]
            L = float(np.linalg.norm(d))
            if L == 0:
                raise ParameterError("waypoints", f"waypoints {i} and {i + 1} coincide")
            q.append(d / L)
        tang = [0.0]
        for i in range(1, len(w) - 1):
            cosang = float(np.clip(-q[i - 1] @ q[i], -1.0, 1.0))
            rho_ang = math.acos(cosang)
            if rho_ang < 1e-9:
                raise ParameterError("waypoints", f"the path reverses at waypoint {i} (a fillet "
                                                  "needs a turn of less than 180 deg)")
            tang.append(0.0 if abs(rho_ang - math.pi) < 1e-12 else R / math.tan(rho_ang / 2))
        tang.append(0.0)
        for i in range(len(w) - 1):
            L = float(np.linalg.norm(w[i + 1] - w[i]))
            need = tang[i] + tang[i + 1]
            if need > L:
                d = 6               # enough digits that the two lengths never print equal
                while d < 17 and f"{L:.{d}g}" == f"{need:.{d}g}":
                    d += 1
                raise ParameterError("waypoints", f"waypoints {i} and {i + 1} are {L:.{d}g} m "
                                                  f"apart, closer than the fillets of radius "
                                                  f"R = {R:g} m allow ({need:.{d}g} m)")
        segs = []
        for i in range(1, len(w) - 1):
            qa, qb = q[i - 1], q[i]
            if tang[i] == 0.0:          # straight through (no turn)
                continue
            rho_ang = math.acos(float(np.clip(-qa @ qb, -1.0, 1.0)))
            dq = qa - qb
            c = w[i] - R / math.sin(rho_ang / 2) * dq / np.linalg.norm(dq)
            lam = 1.0 if qa[0] * qb[1] - qa[1] * qb[0] > 0 else -1.0
            start = segs[-1]["z"] if segs else w[0]
            segs.append({"kind": "line", "r": start.copy(), "q": qa.copy(),
                         "z": w[i] - tang[i] * qa, "n": qa.copy()})
            segs.append({"kind": "orbit", "c": c, "rho": R, "lam": lam,
                         "z": w[i] + tang[i] * qb, "n": qb.copy()})
        start = segs[-1]["z"] if segs else w[0]
        segs.append({"kind": "line", "r": start.copy(), "q": q[-1].copy(), "z": w[-1].copy(),
                     "n": q[-1].copy()})
        return cls(segs, R)

    @classmethod
    def dubins_path(cls, configurations, R, Vg=None, phi_max=None, g=9.81):
        """Oriented waypoints [(p, χ), ...] joined by the shortest Dubins paths ([BM12] §11.2).

        Each Dubins path adds its three pieces (orbit, line or orbit, orbit) with their switching
        half-planes (:func:`dubins`); the path ends with the last configuration.
        """
        R = _check_radius(R, Vg, phi_max, g)
        if len(configurations) < 2:
            raise ParameterError("configurations", "must be at least two (position, course) pairs")
        segs = []
        for (ps, cs), (pe, ce) in zip(configurations[:-1], configurations[1:]):
            path = dubins(ps, cs, pe, ce, R)
            p0 = np.asarray(ps, dtype=float).ravel()
            depth = float(p0[2]) if p0.size == 3 else 0.0
            for (kind, L, c, lam), (z, n) in zip(path.segments, path.half_planes):
                if kind == "S":
                    segs.append({"kind": "line", "r": z - L * n, "q": n.copy(), "z": z, "n": n})
                else:
                    # an arc longer than a half turn starts inside its own end half-plane: the
                    # book's manager waits for the opposite half-plane first ([BM12] Alg. 8)
                    segs.append({"kind": "orbit", "c": np.array([c[0], c[1], depth]), "rho": R,
                                 "lam": float(lam), "z": z, "n": n,
                                 "pre": bool(L > math.pi * R)})
        return cls(segs, R)

    # ------------------------------------------------------------------ use
    def __len__(self):
        return len(self.segments)

    def table(self):
        """Segment data as an (n, 19) array: is_line, r(3), q(3), c(3), rho, lam, z(3), n(3), pre
        (pre: the segment ends only after the opposite half-plane was entered first)."""
        rows = []
        for s in self.segments:
            line = s["kind"] == "line"
            r = s["r"] if line else np.zeros(3)
            q = s["q"] if line else np.array([1.0, 0.0, 0.0])
            c = s["c"] if not line else np.zeros(3)
            rows.append([float(line), *r, *q, *c, s.get("rho", 1.0), s.get("lam", 1.0),
                         *s["z"], *s["n"], float(s.get("pre", False))])
        return np.array(rows)

    def follower_model(self, chi_inf=math.radians(60), k_path=0.02, k_orbit=2.0,
                       name="path_manager", state="segment"):
        r"""Path manager and followers as a guidance :class:`~gnc_sym.model.Model`.

        State ``segment`` (index i of the active segment, :math:`\dot i = 0`) with the discrete
        update :math:`i^+ = i + [(p - z_i)\cdot n_i \ge 0]` (up to the last segment; for an arc
        longer than a half turn only once the state ``armed`` records that the opposite
        half-plane :math:`(p - z_i)\cdot n_i < 0` was entered, [BM12] Algorithm 8); outputs
        ``chi_c`` and ``h_c`` of :func:`straight_line_follower` (line) or
        :func:`orbit_follower` (orbit) for the active segment, and ``e_path`` its path error
        (cross-track e_py of a line, d − ρ of an orbit).

        Inputs ``p_n, p_e, h`` (m), ``chi`` (rad); parameters ``chi_inf`` (rad), ``k_path``
        (1/m), ``k_orbit`` (all > 0; convergence conditions of [BM12] Theorems 10.1, 10.2).
        """
        from .model import Model

        T = self.table()
        n = len(T)
        m = Model(name, description="fillet/Dubins path manager with line and orbit followers")
        i = m.state(state, doc="index of the active path segment")
        pn, pe, h = m.input("p_n", unit="m"), m.input("p_e", unit="m"), m.input("h", unit="m")
        chi = m.input("chi", unit="rad")
        ci = m.param("chi_inf", chi_inf, unit="rad", domain="positive",
                     doc="approach angle of the line follower (0, pi/2]")
        kp = m.param("k_path", k_path, unit="1/m", domain="positive", doc="line follower gain")
        ko = m.param("k_orbit", k_orbit, domain="positive", doc="orbit follower gain")
        ind = [i == j for j in range(n)] if n > 1 else [ca.SX(1)]
        col = [sum(ind[j] * float(T[j, k]) for j in range(n)) for k in range(T.shape[1])]
        is_line = col[0]
        r, q, c = col[1:4], col[4:7], col[7:10]
        rho, lam, z, nn = col[10], col[11], col[12:15], col[15:18]
        p = [pn, pe, -h]
        chi_l, h_l, e_l = straight_line_follower(p, chi, r, q, ci, kp)
        chi_o, h_o, e_o = orbit_follower(p, chi, c, rho, lam, ko)
        side = (pn - z[0]) * nn[0] + (pe - z[1]) * nn[1] + (-h - z[2]) * nn[2]
        armed = m.state("armed", doc="1 once the opposite half-plane was entered (long arcs)")
        pre = col[18]
        go = ca.logic_and(ca.logic_and(side >= 0, ca.logic_or(pre < 0.5, armed > 0.5)),
                          i < n - 1)
        m.set_dynamics({state: 0, "armed": 0})
        m.set_update({state: i + go,
                      "armed": ca.if_else(go, 0, ca.logic_or(armed > 0.5, side < 0))})
        m.output("chi_c", is_line * chi_l + (1 - is_line) * chi_o, unit="rad")
        m.output("h_c", is_line * h_l + (1 - is_line) * h_o, unit="m")
        m.output("e_path", is_line * e_l + (1 - is_line) * e_o, unit="m")
        return m
