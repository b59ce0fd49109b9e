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
  vector; the switch is written with branch-free CasADi operations and runs in generated C.

Reference
---------
[F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley
2021, Ch. 12 (guidance systems).
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .errors import GncError, ParameterError
from .kinematics import ssa
from .model import check_value

__all__ = ["path_errors", "los_proportional", "los_lookahead", "crab_angle", "crab_angle_current",
           "course_to_heading", "WaypointManager"]

_SYM = (ca.SX, ca.MX)


def _is_sym(*args):
    return any(isinstance(a, _SYM) for a in args)


def _f(x):
    """Python float of a number (0-d array, numpy scalar)."""
    return float(np.asarray(x, dtype=float))


def path_errors(N, E, wp_k, wp_k1):
    """Along-track distance, cross-track error and path angle relative to a straight segment.

    χ_p = atan2(E_{k+1} − E_k, N_{k+1} − N_k) and, rotating the position into the path frame
    ([F21] §12.4.1, eq. 12.55),

    s   =  (N − N_k) cos χ_p + (E − E_k) sin χ_p     (along track, from waypoint k),
    y_e = −(N − N_k) sin χ_p + (E − E_k) cos χ_p     (cross track, positive to starboard).

    Parameters
    ----------
    N, E : float, numpy array or casadi symbol
        Position (m); arrays broadcast (a whole trajectory at once).
    wp_k, wp_k1 : sequence of two floats (or arrays) or casadi symbols
        Previous waypoint (N_k, E_k) and active waypoint (N_{k+1}, E_{k+1}) (m).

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

        χ_p = atan2(E_{k+1} − E_k, N_{k+1} − N_k) of every segment is computed once (``math``, the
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
