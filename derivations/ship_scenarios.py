"""Ship waypoint mission: the ``ship-waypoints`` scenario, its benchmark, and the autopilot C export.

The closed loop (DESIGN.md, contract "ship-waypoints"; exam Problem 1, 1e–1h):

- plant: :func:`gnc_sym.models.ship.path_following`, Ṅ = U cos ψ, Ė = U sin ψ, ψ̇ = r,
  ṙ = (K δ − r)/T ([F21] Ch. 7 Nomoto, Ch. 12);
- waypoint manager: circle of acceptance R, checked at the start of each step before the
  guidance (:class:`gnc_sym.guidance.WaypointManager`; the active index is the 5th state);
- guidance: lookahead LOS ψ_d = χ_p + atan(−y_e/Δ) ([F21] §12.4.2);
- autopilot: PD δ = sat(−K_p ssa(ψ − ψ_d) − K_d r) (:func:`gnc_sym.control.pd_heading`) with the
  1f pole-placement gains (:func:`gnc_sym.models.ship.nomoto_pd_gains`), ω_n from the −3.01 dB
  bandwidth ω_b ([F21] §15.3);
- RK4, h = 0.1 s, δ held over the step; whole run in one call of the blocked run of
  :func:`gnc_sym.simulate.simulate` (generated C).

``SCENARIOS["ship-waypoints"]`` (``simulate``, ``bench``) and ``CODEGEN["ship-autopilot"]`` follow
docs/PROTOCOL.md. :func:`run_mission` simulates a mission for any ship (exam 1h) with Δ and R chosen
from the ship's turning ability (ERRATA 11).

[F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley 2021.
"""
from __future__ import annotations

import ctypes
import functools
import math
import os
import subprocess
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import casadi as ca
import numpy as np

from gnc_sym import codegen, simulate as sim
from gnc_sym.control import pd_heading
from gnc_sym.errors import DesignError, GncError, ParameterError
from gnc_sym.guidance import WaypointManager, los_lookahead, path_errors
from gnc_sym.io import (check_output_file, check_ranges, prepare_out_dir, resolve_params,
                        savefig_atomic)
from gnc_sym.kinematics import ssa
from gnc_sym.model import interconnect
from gnc_sym.models import ship

__all__ = ["SCENARIOS", "CODEGEN", "PARAMS", "WAYPOINTS", "STATE_NAMES", "pd_gains",
           "autopilot_law", "mission_loop", "closed_loop_step", "simulate", "bench", "run_mission",
           "export_autopilot", "numpy_loop", "handwritten_c_loop"]

#: The ship-waypoints waypoints (N, E) in m, visited cyclically (DESIGN.md contract).
WAYPOINTS = ((0.0, 0.0), (2000.0, 0.0), (2000.0, 2000.0), (0.0, 2000.0))
#: States of the simulated loop: the ship's four and the active waypoint index.
STATE_NAMES = ["N", "E", "psi", "r", "waypoint"]
#: Scenario parameters {name: (default, domain, unit, doc)} (``--set`` of ``gnc-sym simulate``).
PARAMS = {
    "T": (22.0, "positive", "s", "Nomoto time constant"),
    "K": (0.1, "nonzero", "1/s", "Nomoto gain"),
    "U": (5.0, "positive", "m/s", "forward speed"),
    "Delta": (100.0, "positive", "m", "LOS lookahead distance"),
    "R": (100.0, "positive", "m", "circle-of-acceptance radius"),
    "zeta": (1.0, "positive", "", "heading-loop relative damping"),
    "omega_b": (0.3, "positive", "rad/s", "heading-loop bandwidth (-3.01 dB)"),
    "delta_max_deg": (35.0, "positive", "deg", "rudder limit"),
    "h": (0.1, "positive", "s", "RK4 step"),
}
#: Physically sensible magnitudes, checked up front (gnc_sym.io.check_ranges).
RANGES = {
    "T": (1e-3, 1e5, "s", "a ship's Nomoto time constant"),
    "K": (1e-6, 1e3, "1/s", "a ship's Nomoto gain"),
    "U": (1e-4, 1e3, "m/s", "a vessel's forward speed"),
    "Delta": (1e-3, 1e7, "m", "a lookahead distance"),
    "R": (1e-3, 1e7, "m", "an acceptance radius"),
    "zeta": (1e-3, 1e3, "", "a relative damping"),
    "omega_b": (1e-6, 1e3, "rad/s", "a heading-loop bandwidth"),
    "delta_max_deg": (1e-6, 90.0, "deg", "a rudder limit"),
    "h": (1e-6, 10.0, "s", "an RK4 step"),
}
DEFAULT_STEPS = 20000       # 2000 s: more than one lap of the 8 km square at 5 m/s
BENCH_STEPS = 1_000_000     # one call of the generated C
NUMPY_STEPS = 20000         # the per-step Python loop runs on this prefix
#: Order of the hand-written C loop's parameter array (the reference of the benchmark).
_HAND_PARAMS = ["T", "K", "U", "Kp", "Kd", "Delta", "delta_max", "h"]


# ------------------------------------------------------------------------------------ design
def pd_gains(T, K, zeta, omega_b):
    """PD heading-autopilot gains for the Nomoto ship from the bandwidth (exam 1f; [F21] §15.3).

    ω_n from ω_b = ω_n √(1 − 2ζ² + √(4ζ⁴ − 4ζ² + 2))
    (:func:`gnc_sym.design.omega_n_from_bandwidth`), then the pole-placement gains
    K_p = T ω_n²/K, K_d = (2ζω_n T − 1)/K of :func:`gnc_sym.models.ship.nomoto_pd_gains`.

    Returns
    -------
    omega_n (rad/s), Kp (rad/rad), Kd (s)

    Raises
    ------
    DesignError
        When the design needs derivative feedback of the wrong sign (2ζω_n T < 1, e.g. ζ = 0.1
        for the exam's ship, ERRATA 8), naming zeta.
    """
    from gnc_sym.design import omega_n_from_bandwidth   # scipy.optimize: only when designing

    omega_n = float(omega_n_from_bandwidth(zeta, omega_b))
    Kp, Kd = ship.nomoto_pd_gains(T, K, zeta, omega_n)
    return omega_n, Kp, Kd


def autopilot_law(x, wp_k, wp_k1, Kp, Kd, Delta, delta_max):
    """Lookahead LOS + PD heading autopilot with rudder saturation.

    (s, y_e, χ_p) = path_errors(N, E, wp_k, wp_k1), ψ_d = ssa(χ_p + atan(−y_e/Δ)),
    δ = sat(−K_p ssa(ψ − ψ_d) − K_d r, δ_max) (:func:`gnc_sym.control.pd_heading`)
    ([F21] §12.4.2 and §15.3; exam 1g).

    Parameters
    ----------
    x : sequence (N, E, psi, r) (m, m, rad, rad/s), numbers or CasADi symbols.
    wp_k, wp_k1 : (N, E) of the previous and the active waypoint (m).
    Kp, Kd, Delta, delta_max : gains, lookahead (m) and rudder limit (rad).

    Returns
    -------
    delta (rad), psi_d (rad), y_e (m)
    """
    N, E, psi, r = x[0], x[1], x[2], x[3]
    _s, y_e, chi_p = path_errors(N, E, wp_k, wp_k1)
    psi_d = los_lookahead(y_e, chi_p, Delta)
    delta = pd_heading(psi, psi_d, r, Kp, Kd, delta_max)
    return delta, psi_d, y_e


def mission_loop(wpm, outputs=None):
    """The waypoint mission as one Model, composed by signal name ([F21] Ch. 12, 15).

    ship (:func:`gnc_sym.models.ship.path_following`: N, E, ψ, r; input δ) ∘ guidance
    (:meth:`gnc_sym.guidance.WaypointManager.los_model`: the active waypoint as a state switched
    at the start of each step, lookahead LOS ψ_d) ∘ autopilot
    (:func:`gnc_sym.models.ship.pd_autopilot`: δ = sat(−K_p ssa(ψ − ψ_d) − K_d r)), connected
    where names meet (:func:`gnc_sym.model.interconnect`). Parameters ``T, K, U, Delta, R, Kp,
    Kd, delta_max`` by name.
    """
    return interconnect([ship.path_following(), wpm.los_model(), ship.pd_autopilot()],
                        name="ship_waypoints", outputs=outputs)


def closed_loop_step(wpm, h, outputs=("delta",)):
    """One RK4 step of the mission loop: a named :class:`gnc_sym.simulate.Step`.

    x = [N, E, ψ, r, waypoint] (the active index k, k̇ = 0 between switches); the waypoint switch
    at the start of the step, then guidance and autopilot, then RK4 with δ held over the step
    (:meth:`gnc_sym.model.Model.step` with ``hold=["delta"]``). ``outputs`` chooses the stored
    signals (any of ``delta, psi_d, y_e, chi_p``).
    """
    return mission_loop(wpm, outputs=list(outputs)).step(h, hold=["delta"],
                                                          name="ship_waypoints_step")


def _resolve(params):
    """Scenario parameters (defaults + overrides, checked) and the derived design."""
    P = check_ranges(resolve_params(PARAMS, params), RANGES)
    try:
        wn, Kp, Kd = pd_gains(P["T"], P["K"], P["zeta"], P["omega_b"])
    except DesignError as e:   # a joint condition: name every parameter in it
        raise DesignError(f"{e}; 2*zeta*omega_n*T > 1 involves 'zeta' = {P['zeta']:g}, "
                          f"'omega_b' = {P['omega_b']:g} rad/s and 'T' = {P['T']:g} s") from None
    P.update(omega_n=wn, Kp=Kp, Kd=Kd, delta_max=math.radians(P["delta_max_deg"]))
    return P


def _waypoint_manager(P):
    """The scenario's path: :data:`WAYPOINTS` visited cyclically, circle of acceptance ``P["R"]``."""
    return WaypointManager(WAYPOINTS, P["R"], cyclic=True, name="R")


def _loop_params(P):
    """The loop's parameters by name, from the resolved scenario parameters and design."""
    return {n: P[n] for n in ("T", "K", "U", "Delta", "R", "Kp", "Kd", "delta_max")}


def _x0(wpm):
    """Start at waypoint 0 with ψ = r = 0, heading for waypoint 1."""
    N0, E0 = wpm.waypoints[0]
    return np.array([N0, E0, 0.0, 0.0, 1.0])


def _cross_track(wpm, X):
    """y_e of every stored state relative to its active segment (vectorised path_errors)."""
    k = np.rint(X[:, 4]).astype(int)
    n = wpm.n
    if wpm.cyclic:
        act, prev = k % n, (k - 1) % n
    else:
        act = np.clip(k, 1, n - 1)
        prev = act - 1
    a, b = wpm.waypoints[prev], wpm.waypoints[act]
    return path_errors(X[:, 0], X[:, 1], a.T, b.T)[1]


def _final_state(x):
    """Contract final_state: N, E, psi (wrapped with ssa), r, waypoint (int)."""
    return {"N": float(x[0]), "E": float(x[1]), "psi": float(ssa(x[2])), "r": float(x[3]),
            "waypoint": int(round(x[4]))}


def _run(wpm, P, steps, backend="c"):
    step = closed_loop_step(wpm, P["h"])
    return sim.simulate(step, dict(zip(STATE_NAMES, _x0(wpm))), steps, params=_loop_params(P),
                        backend=backend)


def _check_steps(steps, default):
    from gnc_sym.errors import ParameterError

    if steps is None:
        return default
    if isinstance(steps, bool) or int(steps) != steps or steps < 1:
        raise ParameterError("steps", "must be an integer >= 1", steps)
    return int(steps)


# ------------------------------------------------------------------------------------ simulate
def simulate(steps=None, out=None, plots=None, force=False, params=None):
    """Run the ``ship-waypoints`` mission in generated C and summarise it (DESIGN.md contract).

    Parameters
    ----------
    steps : int, optional
        RK4 steps of h = 0.1 s (default 20000, i.e. 2000 s, more than one lap).
    out : path, optional
        CSV of the whole trajectory (t and the five states); refused if it exists unless ``force``.
    plots : path, optional
        Folder for ``track.png``, ``cross_track.png`` and ``rudder.png``; refused if not empty
        unless ``force``.
    force : bool
        Allow overwriting.
    params : dict, optional
        Overrides of :data:`PARAMS` (e.g. ``{"U": 8}``).

    Returns
    -------
    dict
        ``steps``, ``dt``, ``final_state``, ``waypoints_reached`` (switches), ``max_cross_track``
        (m), ``max_abs_rudder`` (rad), the design (``Kp``, ``Kd``, ``omega_n``), ``backend`` and
        the files written.
    """
    steps = _check_steps(steps, DEFAULT_STEPS)
    P = _resolve(params)
    wpm = _waypoint_manager(P)
    if out is not None:   # every refusal before the run
        check_output_file(out, force)
    if plots is not None:
        plot_dir = prepare_out_dir(plots, force, create=False)
    res = _run(wpm, P, steps)
    X = res.x
    y_e = _cross_track(wpm, X)
    summary = {
        "steps": steps, "dt": P["h"], "final_state": _final_state(X[-1]),
        "waypoints_reached": int(np.count_nonzero(np.diff(X[:, 4]))),
        "max_cross_track": float(np.max(np.abs(y_e))),
        "max_abs_rudder": float(np.max(np.abs(res.outputs["delta"]))),
        "Kp": P["Kp"], "Kd": P["Kd"], "omega_n": P["omega_n"], "backend": res.backend,
        "files": [],
    }
    if out is not None:
        summary["files"].append(str(res.to_csv(out, force=force)))
    if plots is not None:
        summary["files"] += _plots(res, y_e, wpm, prepare_out_dir(plot_dir, force=True))
    return summary


def _plots(res, y_e, wpm, folder):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    files = []
    wp = np.vstack([wpm.waypoints, wpm.waypoints[:1]]) if wpm.cyclic else wpm.waypoints
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    ax.plot(wp[:, 1], wp[:, 0], "k--", lw=1, label="path")
    for n_, e_ in wpm.waypoints:
        ax.add_patch(plt.Circle((e_, n_), wpm.R, fill=False, color="0.6"))
    ax.plot(res["E"], res["N"], lw=1.5, label="ship")
    ax.set(xlabel="E (m)", ylabel="N (m)", aspect="equal", title="Track")
    ax.legend(loc="best")
    files.append(folder / "track.png")
    savefig_atomic(fig, files[-1], force=True, dpi=120, bbox_inches="tight")
    plt.close(fig)
    for name, data, label, t in (
            ("cross_track", y_e, "y_e (m)", res.t),
            ("rudder", np.degrees(res.outputs["delta"]), "δ (deg)", res.t[:-1])):
        fig, ax = plt.subplots(figsize=(7, 3))
        ax.plot(t, data, lw=1)
        ax.set(xlabel="t (s)", ylabel=label, title=name.replace("_", "-"))
        ax.grid(True, alpha=0.3)
        files.append(folder / f"{name}.png")
        savefig_atomic(fig, files[-1], force=True, dpi=120, bbox_inches="tight")
        plt.close(fig)
    return [str(f) for f in files]


# ------------------------------------------------------------------------------------ reference loops
def numpy_loop(steps, params=None):
    """The same mission as a plain per-step numpy loop (the benchmark's reference).

    Same equations in the same order as :func:`closed_loop_step`: switch, guidance (the numeric
    branch of :mod:`gnc_sym.guidance`), PD with saturation, RK4 of the path-following model with
    δ held. Returns the states (steps+1, 5) and the rudder (steps,).
    """
    P = _resolve(params)
    wpm = _waypoint_manager(P)
    T, K, U, h = P["T"], P["K"], P["U"], P["h"]
    Kp, Kd, Delta, dmax = P["Kp"], P["Kd"], P["Delta"], P["delta_max"]

    def f(x, delta):
        return np.array([U * np.cos(x[2]), U * np.sin(x[2]), x[3], (K * delta - x[3]) / T])

    X = np.empty((steps + 1, 5))
    D = np.empty(steps)
    X[0] = _x0(wpm)
    x, k = X[0, :4].copy(), X[0, 4]
    for i in range(steps):
        k = wpm.update(k, x[0], x[1])
        a, b = wpm.segment(k)
        delta = autopilot_law(x, a, b, Kp, Kd, Delta, dmax)[0]
        k1 = f(x, delta)
        k2 = f(x + h / 2 * k1, delta)
        k3 = f(x + h / 2 * k2, delta)
        k4 = f(x + h * k3, delta)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        X[i + 1, :4], X[i + 1, 4], D[i] = x, k, delta
    return X, D


_HAND_C = r"""
/* ship-waypoints mission, written by hand: the reference for the generated C. */
#include <math.h>
#define PI 3.14159265358979323846
static double ssa(double a) { return a - 2.0 * PI * floor((a + PI) / (2.0 * PI)); }

void ship_loop(long n, const double *x0, const double *p, const double *wp, int nwp, double R,
               double *X, double *D)
{
    const double T = p[0], K = p[1], U = p[2], Kp = p[3], Kd = p[4], Delta = p[5], dmax = p[6];
    const double h = p[7];
    double N = x0[0], E = x0[1], psi = x0[2], r = x0[3];
    int k = (int)x0[4];
    long i;
    for (i = 0; i < 5; ++i) X[i] = x0[i];
    for (i = 0; i < n; ++i) {
        double dN = wp[2 * k] - N, dE = wp[2 * k + 1] - E;
        if (dN * dN + dE * dE <= R * R) k = (k + 1) % nwp;
        int kp = (k + nwp - 1) % nwp;
        double N0 = wp[2 * kp], E0 = wp[2 * kp + 1], N1 = wp[2 * k], E1 = wp[2 * k + 1];
        double chi = atan2(E1 - E0, N1 - N0);
        double ye = -(N - N0) * sin(chi) + (E - E0) * cos(chi);
        double psi_d = ssa(chi + atan(-ye / Delta));
        double d = -Kp * ssa(psi - psi_d) - Kd * r;
        d = d > dmax ? dmax : (d < -dmax ? -dmax : d);
        /* RK4, delta held */
        double k1N = U * cos(psi), k1E = U * sin(psi), k1p = r, k1r = (K * d - r) / T;
        double p2 = psi + h / 2 * k1p, r2 = r + h / 2 * k1r;
        double k2N = U * cos(p2), k2E = U * sin(p2), k2p = r2, k2r = (K * d - r2) / T;
        double p3 = psi + h / 2 * k2p, r3 = r + h / 2 * k2r;
        double k3N = U * cos(p3), k3E = U * sin(p3), k3p = r3, k3r = (K * d - r3) / T;
        double p4 = psi + h * k3p, r4 = r + h * k3r;
        double k4N = U * cos(p4), k4E = U * sin(p4), k4p = r4, k4r = (K * d - r4) / T;
        N += h / 6 * (k1N + 2 * k2N + 2 * k3N + k4N);
        E += h / 6 * (k1E + 2 * k2E + 2 * k3E + k4E);
        psi += h / 6 * (k1p + 2 * k2p + 2 * k3p + k4p);
        r += h / 6 * (k1r + 2 * k2r + 2 * k3r + k4r);
        double *x = X + 5 * (i + 1);
        x[0] = N; x[1] = E; x[2] = psi; x[3] = r; x[4] = (double)k;
        D[i] = d;
    }
}
"""


def _hand_c_library(opt="-O2"):
    """Compile :data:`_HAND_C` with ``opt`` (``-O2``; the benchmark uses ``-O3``) into a temporary
    shared library (None: no compiler)."""
    cc = codegen.find_compiler()
    if cc is None:
        return None
    tmp = tempfile.mkdtemp(prefix="gnc_sym_handc_")
    src, lib = os.path.join(tmp, "ship_loop.c"), os.path.join(tmp, "ship_loop.so")
    Path(src).write_text(_HAND_C)
    proc = subprocess.run([*cc, opt, "-fPIC", "-shared", src, "-o", lib, "-lm"],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise codegen.CompileError(f"hand-written C loop failed to compile:\n{proc.stderr[-2000:]}")
    so = ctypes.CDLL(lib)
    dp = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
    so.ship_loop.argtypes = [ctypes.c_long, dp, dp, dp, ctypes.c_int, ctypes.c_double, dp, dp]
    so.ship_loop.restype = None
    return so.ship_loop


def handwritten_c_loop(steps, params=None, fn=None):
    """The mission as a plain hand-written C loop (compiled now with -O2); (X, D) or None."""
    fn = fn or _hand_c_library()
    if fn is None:
        return None
    P = _resolve(params)
    wpm = _waypoint_manager(P)
    X = np.empty((steps + 1, 5))
    D = np.empty(steps)
    p = np.array([P[n] for n in _HAND_PARAMS], dtype=float)
    fn(steps, _x0(wpm), p, np.ascontiguousarray(wpm.waypoints), wpm.n, wpm.R, X, D)
    return X, D


# ------------------------------------------------------------------------------------ bench
def _agree(A, B, label, rtol=1e-8, atol=1e-6):
    if A.shape != B.shape or not np.allclose(A, B, rtol=rtol, atol=atol):
        diff = np.max(np.abs(A - B)) if A.shape == B.shape else f"shapes {A.shape} {B.shape}"
        raise GncError(f"bench ship-waypoints: {label} disagree (max difference {diff})")


@functools.lru_cache(maxsize=1)
def numba_loop_function():
    """The mission's loop as a numba ``@njit`` function (the same equations as :data:`_HAND_C`),
    or ``None`` when numba is not installed (the ``bench`` extra). Compiled on first call."""
    try:
        import numba
    except ImportError:
        return None
    PI = math.pi

    @numba.njit(cache=False, fastmath=False)
    def ship_loop(n, x0, p, wp, nwp, R, X, D):   # pragma: no cover - compiled by numba
        T, K, U, Kp, Kd, Delta, dmax, h = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]
        N, E, psi, r = x0[0], x0[1], x0[2], x0[3]
        k = int(x0[4])
        for i in range(5):
            X[0, i] = x0[i]
        for i in range(n):
            dN, dE = wp[k, 0] - N, wp[k, 1] - E
            if dN * dN + dE * dE <= R * R:
                k = (k + 1) % nwp
            kp = (k + nwp - 1) % nwp
            N0, E0, N1, E1 = wp[kp, 0], wp[kp, 1], wp[k, 0], wp[k, 1]
            chi = math.atan2(E1 - E0, N1 - N0)
            ye = -(N - N0) * math.sin(chi) + (E - E0) * math.cos(chi)
            a = chi + math.atan(-ye / Delta)
            psi_d = a - 2.0 * PI * math.floor((a + PI) / (2.0 * PI))
            b = psi - psi_d
            d = -Kp * (b - 2.0 * PI * math.floor((b + PI) / (2.0 * PI))) - Kd * r
            d = dmax if d > dmax else (-dmax if d < -dmax else d)
            k1N, k1E, k1p, k1r = U * math.cos(psi), U * math.sin(psi), r, (K * d - r) / T
            p2, r2 = psi + h / 2 * k1p, r + h / 2 * k1r
            k2N, k2E, k2p, k2r = U * math.cos(p2), U * math.sin(p2), r2, (K * d - r2) / T
            p3, r3 = psi + h / 2 * k2p, r + h / 2 * k2r
            k3N, k3E, k3p, k3r = U * math.cos(p3), U * math.sin(p3), r3, (K * d - r3) / T
            p4, r4 = psi + h * k3p, r + h * k3r
            k4N, k4E, k4p, k4r = U * math.cos(p4), U * math.sin(p4), r4, (K * d - r4) / T
            N += h / 6 * (k1N + 2 * k2N + 2 * k3N + k4N)
            E += h / 6 * (k1E + 2 * k2E + 2 * k3E + k4E)
            psi += h / 6 * (k1p + 2 * k2p + 2 * k3p + k4p)
            r += h / 6 * (k1r + 2 * k2r + 2 * k3r + k4r)
            X[i + 1, 0], X[i + 1, 1], X[i + 1, 2], X[i + 1, 3], X[i + 1, 4] = N, E, psi, r, k
            D[i] = d

    return ship_loop


#: Interleaved rounds of the benchmark (each round times every contender once, in turn).
BENCH_ROUNDS = 7


def bench(steps=None):
    """Time the mission as generated C, CasADi VM and numpy loop (DESIGN.md ``gnc-sym bench``).

    All run the same closed loop; the numpy loop on the first min(steps, 20000) steps. Their
    trajectories and rudder angles are checked to agree (rtol 1e-8, atol 1e-6 on every stored
    state and on δ; the numpy loop on the common prefix), else :class:`GncError`; the API run and
    the compiled loop must agree bit for bit. Contenders, timed in turn in each of
    :data:`BENCH_ROUNDS` rounds (so that a busy machine slows all alike), by process CPU time
    and by wall time:

    - ``api``: :func:`gnc_sym.simulate.simulate` of the named step (result by name, NaN scan);
    - ``compiled_loop``: the same library's driver writing the trajectory
      (:meth:`gnc_sym.simulate.CompiledRun.trajectory`);
    - ``tight_loop``: the limit, the same generated step in the driver's loop that keeps only
      the state (``CompiledRun.mc`` of one run, nothing stored);
    - ``handwritten_c``: :data:`_HAND_C` compiled with ``-O3`` (the same equations by hand);
    - ``numba``: the same equations as a numba ``@njit`` loop, when numba is installed.

    Returns
    -------
    dict
        ``steps``, ``dt``, ``final_state``, ``ns_per_step`` (``generated_c``, ``casadi_vm``,
        ``numpy_loop``) as in the contract, plus ``cpu_ns_per_step`` and ``wall_ns_per_step``
        (medians over the rounds, per contender), ``cpu_ratios`` (medians of the per-round
        CPU-time ratios: ``api_vs_handwritten_c``, ``api_vs_numba``,
        ``compiled_loop_vs_handwritten_c``, ``compiled_loop_vs_tight_loop``,
        ``api_vs_compiled_loop``), ``rounds``, ``load_average_1min``, and the older keys
        ``handwritten_c_ns_per_step``, ``ratio_generated_vs_handwritten_c``,
        ``speedup_vs_numpy``, ``numpy_steps`` and ``backend`` (``"c"``, or ``"vm"`` when no
        compiler exists).
    """
    steps = _check_steps(steps, BENCH_STEPS)
    P = _resolve(None)
    wpm = _waypoint_manager(P)
    step = closed_loop_step(wpm, P["h"])
    x0 = _x0(wpm)
    x0_named = dict(zip(STATE_NAMES, x0))
    lp = _loop_params(P)
    pv = step.param_vector(lp)
    run = sim.compile_run(step.function)
    backend = "vm" if run is None else "c"
    hand = _hand_c_library(opt="-O3")
    nb = numba_loop_function()
    if nb is not None:   # compile it outside the timing
        nb(2, x0, np.array([P[n] for n in _HAND_PARAMS], float), np.ascontiguousarray(wpm.waypoints),
           wpm.n, wpm.R, np.empty((3, 5)), np.empty(2))

    def api():
        r = sim.simulate(step, x0_named, steps, params=lp, backend=backend)
        return r.x, r["delta"]

    contenders = {"api": api}
    if run is not None:
        contenders["compiled_loop"] = lambda: run.trajectory(steps, x0, [(None, 0), (pv, 0)])
        contenders["tight_loop"] = lambda: run.mc(1, steps, x0[None, :],
                                                  [(None, 0, 0), (pv[None, :], 0, 0)])
    if hand is not None:
        contenders["handwritten_c"] = lambda: handwritten_c_loop(steps, fn=hand)
    if nb is not None:
        ph = np.array([P[n] for n in _HAND_PARAMS], dtype=float)
        wp = np.ascontiguousarray(wpm.waypoints)

        def numba_run():
            X, D = np.empty((steps + 1, 5)), np.empty(steps)
            nb(steps, x0, ph, wp, wpm.n, wpm.R, X, D)
            return X, D
        contenders["numba"] = numba_run
    cpu = {k: [] for k in contenders}
    wall = {k: [] for k in contenders}
    last = {}
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    for _ in range(BENCH_ROUNDS if run is not None else 3):
        for k, fn in contenders.items():
            c0, w0 = time.process_time(), time.perf_counter()
            last[k] = fn()
            wall[k].append(time.perf_counter() - w0)
            cpu[k].append(time.process_time() - c0)
    t_vm, r_vm = _timed(lambda: sim.simulate(step, x0_named, steps, params=lp, backend="vm"))
    X_c, D_c = last["api"]
    X_vm, D_vm = r_vm.x, r_vm["delta"]
    n_np = min(steps, NUMPY_STEPS)
    t_np, (X_np, D_np) = _timed(lambda: numpy_loop(n_np))
    _agree(X_c, X_vm, "generated C and CasADi VM")
    _agree(D_c, D_vm, "generated C and CasADi VM (rudder)")
    _agree(X_np, X_c[: n_np + 1], "numpy loop and generated C")
    _agree(D_np, D_c[:n_np], "numpy loop and generated C (rudder)")
    if run is not None:
        X_l, outs, _ = last["compiled_loop"]
        if not (np.array_equal(X_l, X_c) and np.array_equal(outs[0][:, 0], D_c)):
            raise GncError("bench ship-waypoints: the API run and the compiled loop differ")
        if not np.array_equal(last["tight_loop"][0][0], X_c[-1]):
            raise GncError("bench ship-waypoints: the tight loop ends elsewhere than the API run")
    for k in ("handwritten_c", "numba"):
        if k in last:
            _agree(last[k][0], X_c, f"{k} and generated C")
            _agree(last[k][1], D_c, f"{k} and generated C (rudder)")

    med = lambda v: float(np.median(v))   # noqa: E731
    cpu_ns = {k: 1e9 * med(v) / steps for k, v in cpu.items()}
    wall_ns = {k: 1e9 * med(v) / steps for k, v in wall.items()}

    def ratio(a, b):
        if a not in cpu or b not in cpu:
            return None
        return med(np.array(cpu[a]) / np.maximum(np.array(cpu[b]), 1e-9))

    ratios = {"api_vs_handwritten_c": ratio("api", "handwritten_c"),
              "api_vs_numba": ratio("api", "numba"),
              "compiled_loop_vs_handwritten_c": ratio("compiled_loop", "handwritten_c"),
              "compiled_loop_vs_tight_loop": ratio("compiled_loop", "tight_loop"),
              "api_vs_compiled_loop": ratio("api", "compiled_loop")}
    t_c = min(wall.get("compiled_loop", wall["api"]))
    ns = {"generated_c": 1e9 * t_c / steps, "casadi_vm": 1e9 * t_vm / steps,
          "numpy_loop": 1e9 * t_np / n_np}
    out = {"steps": steps, "dt": P["h"], "final_state": _final_state(X_c[-1]), "ns_per_step": ns,
           "cpu_ns_per_step": cpu_ns, "wall_ns_per_step": wall_ns, "cpu_ratios": ratios,
           "rounds": len(cpu["api"]), "load_average_1min": load, "cores": os.cpu_count(),
           "numpy_steps": n_np, "backend": backend}
    if hand is not None:
        out["handwritten_c_ns_per_step"] = 1e9 * min(wall["handwritten_c"]) / steps
        out["ratio_generated_vs_handwritten_c"] = t_c / min(wall["handwritten_c"])
    else:
        out["handwritten_c_ns_per_step"] = None
        out["ratio_generated_vs_handwritten_c"] = None
    out["speedup_vs_numpy"] = ns["numpy_loop"] / ns["generated_c"]
    return out


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


# ------------------------------------------------------------------------------------ 1h mission
def mission_design(T, K, U, delta_max):
    """Lookahead Δ and acceptance radius R from the ship's turning ability (exam 1h, ERRATA 11).

    The tightest steady turn at full rudder has radius R_turn = U / (|K| δ_max) ([F21] Ch. 7:
    r_ss = K δ); the ship also runs about U·T before its yaw rate builds up (Nomoto time
    constant). Both lengths scale the geometry:

    Δ = 2 (R_turn + U T),   R = R_turn + U T,

    so that a slow-turning ship (large T, small K) gets a long lookahead (a calm heading loop) and a
    wide circle. :func:`run_mission` caps R at half the shortest leg and enables the along-track
    test (s ≥ L_k − R) as the fallback.

    Returns
    -------
    dict with ``turning_radius``, ``lookahead``, ``acceptance_radius`` (m).
    """
    R_turn = ship.turning_radius(U, K, delta_max)
    R = R_turn + U * T
    return {"turning_radius": R_turn, "lookahead": 2.0 * R, "acceptance_radius": R}


MAX_MISSION_STEPS = 2_000_000   # 3x the sailing time is simulated and stored: ~0.1 GB at this size


def run_mission(params):
    """Simulate a waypoint mission for any ship (exam 1h) in generated C and summarise it.

    The loop is the ``ship-waypoints`` one (LOS + PD autopilot of 1f, RK4 h = 0.1 s) through the
    waypoints once (not cyclic), with Δ and R from :func:`mission_design` unless given, circle of
    acceptance with the along-track fallback, until the last waypoint is reached (or 3× the
    path's sailing time).

    Parameters
    ----------
    params : dict
        ``T`` (s), ``K`` (1/s), ``U`` (m/s); optional ``zeta`` (1), ``omega_b`` (0.3 rad/s),
        ``delta_max_deg`` (35), ``Delta``, ``R`` (m), ``waypoints`` (list of (N, E), default
        :data:`WAYPOINTS`), ``switching`` (``"both"``, or ``"circle"``/``"along_track"``),
        ``h`` (0.1 s). Unknown keys are ignored (1h gets problem 1's parameters).

    Returns
    -------
    dict
        ``acceptance_radius``, ``lookahead``, ``turning_radius`` (m), ``waypoints_reached``,
        ``waypoints_total``, ``max_cross_track`` (m, largest |y_e| of the run, corners included:
        after a switch |y_e| starts at up to R; ``max_cross_track_all`` is the same number, kept
        for callers of the first version), ``max_overshoot`` (m, see :func:`_overshoot`),
        ``switching``,
        ``finished``, ``time`` (s) and the arrays ``t, N, E, psi, r, waypoint, delta, y_e``.

    Raises
    ------
    ParameterError
        A parameter is out of its domain, or R is not shorter than every leg.
    """
    params = dict(params or {})
    wps = np.asarray(params.pop("waypoints", WAYPOINTS), dtype=float)
    switching = params.pop("switching", "both")
    known = {k: v for k, v in params.items() if k in PARAMS}
    base = _resolve({k: v for k, v in known.items() if k not in ("Delta", "R")})
    design = mission_design(base["T"], base["K"], base["U"], base["delta_max"])
    if "Delta" in known:
        design["lookahead"] = resolve_params({"Delta": PARAMS["Delta"]},
                                             {"Delta": known["Delta"]})["Delta"]
    if "R" in known:
        design["acceptance_radius"] = known["R"]
    legs = np.hypot(*np.diff(wps, axis=0).T) if wps.ndim == 2 and len(wps) > 1 else None
    if "R" not in known and legs is not None and legs.size and legs.min() > 0:
        # the rule of thumb must not make R reach the next waypoint: at most half the shortest
        # leg (the along-track test still switches if the ship cannot make the circle)
        design["acceptance_radius"] = min(design["acceptance_radius"], 0.5 * float(legs.min()))
    wpm = WaypointManager(wps, design["acceptance_radius"], cyclic=False,
                          switching=switching, name="R")
    P = dict(base, Delta=design["lookahead"], R=wpm.R)
    length = float(np.sum(wpm.legs))
    steps = int(math.ceil(3.0 * length / P["U"] / P["h"])) + 1
    if steps > MAX_MISSION_STEPS:  # the stored trajectory would not fit in memory
        raise ParameterError("U", f"too slow for this mission: {length:.0f} m of legs at "
                             f"{P['U']:g} m/s need {steps:.3g} RK4 steps of {P['h']:g} s "
                             f"(at most {MAX_MISSION_STEPS:.0e})", P["U"])
    res = _run(wpm, P, steps)
    X, D = res.x, res.outputs["delta"]
    done = np.nonzero(X[:, 4] >= wpm.n)[0]
    end = int(done[0]) if done.size else len(X) - 1
    X, D, t = X[: end + 1], D[:end], res.t[: end + 1]
    y_e = _cross_track(wpm, X)
    return {
        "acceptance_radius": wpm.R, "lookahead": P["Delta"],
        "turning_radius": design["turning_radius"], "switching": switching,
        "waypoints_reached": int(np.count_nonzero(np.diff(X[:, 4]))),
        "waypoints_total": wpm.n - 1, "finished": bool(done.size),
        "max_cross_track": float(np.max(np.abs(y_e))),
        "max_cross_track_all": float(np.max(np.abs(y_e))),
        "max_overshoot": _overshoot(X[:, 4], y_e),
        "time": float(t[-1]), "Kp": P["Kp"], "Kd": P["Kd"], "backend": res.backend,
        "t": t, "N": X[:, 0], "E": X[:, 1], "psi": X[:, 2], "r": X[:, 3], "waypoint": X[:, 4],
        "delta": D, "y_e": y_e, "waypoints": wpm.waypoints,
    }


def _overshoot(k, y_e):
    """Largest |y_e| on the far side of a leg: after the ship first crosses that leg's line.

    Right after a switch y_e jumps to the offset from the new leg (up to R): that corner offset
    is in ``max_cross_track``; this is the path-keeping overshoot (0 when no leg is crossed).
    """
    worst = 0.0
    starts = np.r_[0, np.nonzero(np.diff(k))[0] + 1]
    ends = np.r_[starts[1:], len(k)]
    for a, b in zip(starts, ends):
        y = y_e[a:b]
        if y.size < 2:
            continue
        cross = np.nonzero((np.sign(y[1:]) != np.sign(y[:-1])) | (y[1:] == 0))[0]
        if cross.size and cross[0] + 1 < y.size:
            worst = max(worst, float(np.max(np.abs(y[cross[0] + 1:]))))
    return worst


# ------------------------------------------------------------------------------------ C export
def export_autopilot(out_dir, force=False):
    """Write the standalone C of the ship-waypoints LOS + PD autopilot (``gnc-sym codegen``).

    ``ship_autopilot(x[4], wp_k[2], wp_k1[2]) -> delta`` with the scenario's K_p, K_d (1f, exact),
    Δ = 100 m and δ_max = 35° baked in (:func:`autopilot_law`); files ``ship_autopilot.c/.h``,
    ``Makefile`` and ``example.c``. ``make -C DIR`` builds ``DIR/example``;
    ``DIR/example N E psi r N_k E_k N_k1 E_k1`` prints δ (rad).

    Raises
    ------
    OutputExistsError
        ``out_dir`` is a file, or is not empty and ``force`` is false.

    Returns
    -------
    list of str: the files written.
    """
    out = prepare_out_dir(out_dir, force, create=False)   # a file, or a non-empty folder: refused
    P = _resolve(None)
    x, a, b = ca.SX.sym("x", 4), ca.SX.sym("wp_k", 2), ca.SX.sym("wp_k1", 2)
    delta = autopilot_law(x, a, b, P["Kp"], P["Kd"], P["Delta"], P["delta_max"])[0]
    f = ca.Function("ship_autopilot", [x, a, b], [delta], ["x", "wp_k", "wp_k1"], ["delta"])
    name = "ship_autopilot"
    example = codegen.example_main_source(f, name, ["N", "E", "psi", "r", "N_k", "E_k", "N_k1",
                                                    "E_k1"])
    codegen.export_standalone(f, out, name, example, force=force)
    return [str(out / n) for n in (f"{name}.c", f"{name}.h", "Makefile", "example.c")]


SCENARIOS = {"ship-waypoints": SimpleNamespace(simulate=simulate, bench=bench, params=PARAMS,
                                               doc=__doc__.splitlines()[0],
                                               bytes_per_step=512)}   # memory per step, --steps
CODEGEN = {"ship-autopilot": export_autopilot}
