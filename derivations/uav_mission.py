"""The ``uav-mission`` scenario: the whole fixed-wing chain on the 12-state Aerosonde in generated C.

From the model to the mission, nothing typed twice ([BM12] ch. 4-6, 10, 11):

1. trim at V_a (:func:`gnc_sym.models.uav.trim`) and the chapter-5 coefficients read off the
   exact linearisation (:func:`gnc_sym.fixedwing.tf_coefficients_exact`);
2. the successive-loop-closure autopilot designed from them
   (:func:`gnc_sym.fixedwing.successive_loop_closure`, :func:`gnc_sym.fixedwing.autopilot`);
3. the path: :data:`WAYPOINTS` with fillets of radius R, the line and orbit followers and the
   half-plane switching as a guidance Model (:class:`gnc_sym.guidance.PathManager`);
4. the plant with wind inputs (:func:`gnc_sym.models.uav.uav_model` ``wind=True``) fed by a
   steady wind and the seeded Dryden gusts of :func:`gnc_sym.wind.dryden_model` (the exact
   discrete process inside the compiled step, so ``simulate --set seed=S`` is run S of the
   Monte Carlo's process and ``gnc-sym montecarlo uav-mission`` varies only the seed);
5. composed by name (:func:`gnc_sym.model.interconnect`: plant + autopilot + follower/manager +
   airspeed command), one RK4 step with the actuator commands held (a sampled autopilot,
   :meth:`gnc_sym.model.Model.step`), the whole run in one call of generated C
   (:func:`gnc_sym.simulate.simulate`).

``SCENARIOS["uav-mission"]`` is ``gnc-sym simulate uav-mission``; its JSON is the issue-25
contract ``{"simulate": {"scenario", "params", "waypoints_reached", "max_cross_track_m",
"rms_cross_track_m", "max_altitude_error_m", "max_roll_deg", "saturated_fraction", "gains",
"poles"}}``.

[BM12] R. W. Beard & T. W. McLain, *Small Unmanned Aircraft*, Princeton 2012.
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import casadi as ca
import numpy as np

from gnc_sym import fixedwing as fw
from gnc_sym import simulate as sim
from gnc_sym.errors import ParameterError
from gnc_sym.guidance import PathManager, min_turn_radius
from gnc_sym.kinematics import Rzyx, ssa
from gnc_sym.io import check_output_file, check_ranges, prepare_out_dir, savefig_atomic
from gnc_sym.model import Model, check_value, interconnect
from gnc_sym.models import uav
from gnc_sym.wind import GUSTS, dryden_model, heading_for_course

__all__ = ["SCENARIOS", "PARAMS", "WAYPOINTS", "ACTUATORS", "design", "mission_loop", "setup",
           "run", "simulate", "plot", "text", "flown_gains", "flown_poles", "fmu_system",
           "sweep_problem"]

#: The mission's waypoints (N, E) in m, flown at the altitude h_c: north, east, south, east
#: (a right turn, a right turn, a left turn).
WAYPOINTS = ((0.0, 0.0), (1000.0, 0.0), (1000.0, 1000.0), (0.0, 1000.0), (0.0, 2000.0))
#: Actuators and their limits' parameter names (throttle: [0, 1]).
ACTUATORS = {"delta_e": "delta_e_max", "delta_a": "delta_a_max", "delta_r": "delta_r_max",
             "delta_t": None}
#: Scenario parameters {name: (default, domain, unit, doc)} (``--set`` of ``gnc-sym simulate``).
PARAMS = {
    "Va": (25.0, "positive", "m/s", "airspeed (trim of the design and command)"),
    "wind_n": (0.0, "real", "m/s", "steady wind towards north"),
    "wind_e": (0.0, "real", "m/s", "steady wind towards east"),
    "gust": ("none", "text", "", "Dryden gusts: none, light or moderate ([BM12] Table 4.1)"),
    "seed": (1.0, "nonnegative", "", "seed of the gust noise"),
    "R": (200.0, "positive", "m", "fillet radius"),
    "h_c": (100.0, "positive", "m", "mission altitude"),
    "chi_inf_deg": (60.0, "positive", "deg", "line follower approach angle chi_inf"),
    "k_path": (0.02, "positive", "1/m", "line follower gain"),
    "k_orbit": (2.0, "positive", "", "orbit follower gain"),
    "phi_max_deg": (30.0, "positive", "deg", "roll-command limit"),
    "h": (0.01, "positive", "s", "RK4 step (autopilot sample time)"),
}
TEXT_PARAMS = ("gust",)
RANGES = {
    "Va": (1.0, 200.0, "m/s", "an airspeed (the trim refuses one it cannot fly)"),
    "R": (1.0, 1e5, "m", "a fillet radius"),
    "h_c": (1.0, 1e4, "m", "a mission altitude"),
    "chi_inf_deg": (1e-3, 90.0, "deg", "an approach angle (0, 90]"),
    "phi_max_deg": (1.0, 60.0, "deg", "a roll limit"),
    "h": (1e-4, 0.05, "s", "an RK4 step that resolves the roll loop"),
    "seed": (0.0, 2 ** 32, "", "a seed"),
}


def _resolve(params):
    """Scenario parameters: defaults + overrides, checked (names, domains, ranges, wind < V_a)."""
    params = dict(params or {})
    for k in params:
        if k not in PARAMS:
            raise ParameterError(k, f"unknown parameter of uav-mission (known: {', '.join(PARAMS)})")
    P = {}
    for k, (d, dom, _u, _doc) in PARAMS.items():
        v = params.get(k, d)
        if dom == "text":
            if v not in GUSTS:
                raise ParameterError(k, f"must be one of {', '.join(GUSTS)}", v)
            P[k] = v
        else:
            P[k] = check_value(k, v, dom)
    check_ranges(P, RANGES)
    if P["seed"] != int(P["seed"]):
        raise ParameterError("seed", "must be an integer", P["seed"])
    W = math.hypot(P["wind_n"], P["wind_e"])
    if W >= P["Va"]:
        raise ParameterError("wind_n" if abs(P["wind_n"]) >= abs(P["wind_e"]) else "wind_e",
                             f"the wind speed {W:g} m/s must be below the airspeed Va = "
                             f"{P['Va']:g} m/s")
    Rm = min_turn_radius(P["Va"] + W, math.radians(P["phi_max_deg"]))
    if P["R"] < Rm:
        raise ParameterError("R", f"must be >= the turn radius the roll limit allows at the "
                                  f"largest ground speed Va + wind, Vg^2/(g tan phi_max) = "
                                  f"{Rm:.6g} m", P["R"])
    return P


def design(Va, phi_max=math.radians(30.0)):
    """Trim at V_a, the exact chapter-5 coefficients and the successive-loop-closure design.

    Returns ``(trim, coefficients, LoopDesign)``; a V_a with no trim raises
    :class:`gnc_sym.errors.DesignError` naming it.
    """
    plant = uav.uav_model()
    tr = uav.trim(Va, model=plant)
    coeffs = fw.tf_coefficients_exact(plant, tr.x, tr.u)
    return tr, coeffs, fw.successive_loop_closure(coeffs, Va, phi_max=phi_max)


def _commander():
    m = Model("commands", description="airspeed command")
    Va = m.param("Va", 25.0, unit="m/s", domain="positive", doc="commanded airspeed")
    m.output("Va_c", Va, unit="m/s")
    return m


def _steady_wind(P):
    m = Model("steady_wind", description="steady wind (NED)")
    m.output("wind_n", ca.SX(P["wind_n"]), unit="m/s")
    m.output("wind_e", ca.SX(P["wind_e"]), unit="m/s")
    m.output("wind_d", ca.SX(0.0), unit="m/s")
    return m


def mission_loop(P, tr, des, gusts_inside=False):
    """Plant (with wind inputs) + autopilot + path manager + command, composed by name.

    External inputs: :data:`gnc_sym.models.uav.WIND_INPUTS` (steady wind and gusts per step).
    With ``gusts_inside`` the loop has no inputs: a steady-wind source and the seeded Dryden
    model (:func:`gnc_sym.wind.dryden_model`, parameter ``seed``) feed them, so the step is
    autonomous (the Monte Carlo over gust seeds).
    """
    plant = uav.uav_model(wind=True)
    ap = fw.autopilot(des, trim={"theta": tr.theta, "delta_e": tr.delta_e,
                                 "delta_t": tr.delta_t}, yaw="damper")
    wps = [(n, e, -P["h_c"]) for n, e in WAYPOINTS]
    pm = PathManager.fillets(wps, P["R"], Vg=P["Va"], phi_max=math.radians(P["phi_max_deg"]))
    guide = pm.follower_model(chi_inf=math.radians(P["chi_inf_deg"]), k_path=P["k_path"],
                              k_orbit=P["k_orbit"])
    parts = [plant, ap, guide, _commander()]
    if gusts_inside:
        parts += [_steady_wind(P), dryden_model(P["Va"], P["h"], P["gust"])]
    loop = interconnect(parts, name="uav_mission", inputs=None if gusts_inside else
                        uav.WIND_INPUTS,
                        description="Aerosonde + successive-loop-closure autopilot + fillet "
                                    "path manager with line/orbit followers")
    return loop, pm


def _path_length(pm):
    L = 0.0
    prev = None
    for s in pm.segments:
        if s["kind"] == "line":
            L += float(np.linalg.norm(s["z"] - s["r"]))
        else:
            a0 = math.atan2(*(prev - s["c"])[1::-1]) if prev is not None else 0.0
            a1 = math.atan2(*(s["z"] - s["c"])[1::-1])
            L += s["rho"] * ((s["lam"] * (a1 - a0)) % (2 * math.pi))
        prev = s["z"]
    return L


def setup(params=None, gusts_inside=False):
    """Resolved parameters, trim, design, the composed loop, its path and its start state.

    The start: on the first leg at the trim, carried by the steady wind and crabbed to make good
    the leg's course (:func:`gnc_sym.wind.heading_for_course`), integrators at zero, segment 0.
    Returns a namespace ``P, trim, coefficients, design, loop, path, x0`` (x0 by state name).
    """
    P = _resolve(params)
    tr, coeffs, des = design(P["Va"], math.radians(P["phi_max_deg"]))
    loop, pm = mission_loop(P, tr, des, gusts_inside)
    chi0 = math.atan2(WAYPOINTS[1][1] - WAYPOINTS[0][1], WAYPOINTS[1][0] - WAYPOINTS[0][0])
    psi0, _Vg = heading_for_course(chi0, P["Va"], P["wind_n"], P["wind_e"])
    th = tr.theta
    R = np.asarray(Rzyx(0.0, th, psi0), dtype=float)
    vb = np.array([tr.x[3], 0.0, tr.x[5]]) + R.T @ np.array([P["wind_n"], P["wind_e"], 0.0])
    x0 = {n: 0.0 for n in loop.state_names}
    x0.update(p_n=WAYPOINTS[0][0], p_e=WAYPOINTS[0][1], h=P["h_c"], u=vb[0], v=vb[1], w=vb[2],
              theta=th, psi=psi0, segment=0.0)
    return SimpleNamespace(P=P, trim=tr, coefficients=coeffs, design=des, loop=loop, path=pm,
                           x0=x0)


def run(params=None, backend="c", steps=None):
    """Fly the mission (gusts inside the step); returns a namespace with the result, the path,
    the design and metrics.

    ``steps`` shortens the run (default: the path length at the lowest ground speed, +10 %,
    +20 s). Metrics: ``waypoints_reached`` (of ``len(WAYPOINTS) - 1``), ``max_cross_track_m``
    and ``rms_cross_track_m`` (the path error of the active segment: e_py on lines, d − ρ on
    orbits), ``p95_cross_track_m``, ``settled_cross_track_m`` (per leg after a turn: the largest
    |e_py| on the second half of the leg), ``max_altitude_error_m``, ``max_roll_deg``,
    ``saturated_fraction`` (per actuator, the fraction of steps at a limit).
    """
    s = setup(params, gusts_inside=True)
    P, pm, loop = s.P, s.path, s.loop
    h = P["h"]
    Vg_min = P["Va"] - math.hypot(P["wind_n"], P["wind_e"])
    N = int(steps) if steps else int(math.ceil((_path_length(pm) / Vg_min * 1.1 + 20.0) / h))
    step = loop.step(h, hold=list(ACTUATORS), name="uav_mission_step")
    res = sim.simulate(step, s.x0, N, params={"Va": P["Va"], "seed": P["seed"]},
                       backend=backend)
    s.result, s.N = res, N
    s.metrics = _metrics(res, pm, P, s.design)
    return s


def _metrics(res, pm, P, des):
    X = res.x[:-1]      # the state at the start of each step, beside that step's outputs
    names = res.names
    col = {n: X[:, i] for i, n in enumerate(names)}
    seg = np.rint(col["segment"]).astype(int)
    e = np.asarray(res.outputs["e_path"])
    n_seg = len(pm)
    last = pm.segments[-1]
    xf = res.x[-1]
    final = (xf[names.index("p_n")] - last["z"][0]) * last["n"][0] + \
        (xf[names.index("p_e")] - last["z"][1]) * last["n"][1] >= 0
    orbits = [i for i, s in enumerate(pm.segments) if s["kind"] == "orbit"]
    reached = sum(int(seg.max() > i) for i in orbits) + int(bool(final) and seg.max() == n_seg - 1)
    settled = []
    for i, s in enumerate(pm.segments):
        if s["kind"] != "line" or i == 0:
            continue
        idx = np.nonzero(seg == i)[0]
        if idx.size:
            half = idx[idx.size // 2:]
            settled.append(float(np.max(np.abs(e[half]))))
    sat = {}
    for a, lim in ACTUATORS.items():
        u = np.asarray(res.outputs[a])
        if lim is None:
            at = (u <= 1e-9) | (u >= 1 - 1e-9)
        else:
            at = np.abs(u) >= des.params[lim] * (1 - 1e-9)
        sat[a] = float(np.mean(at))
    h_err = col["h"] - np.asarray(res.outputs["h_c"])
    return {"waypoints_reached": reached, "waypoints": len(WAYPOINTS) - 1,
            "max_cross_track_m": float(np.max(np.abs(e))),
            "rms_cross_track_m": float(np.sqrt(np.mean(e ** 2))),
            "p95_cross_track_m": float(np.percentile(np.abs(e), 95)),
            "settled_cross_track_m": settled,
            "max_altitude_error_m": float(np.max(np.abs(h_err))),
            "max_roll_deg": float(np.degrees(np.max(np.abs(col["phi"])))),
            "saturated_fraction": sat}


def simulate(steps=None, out=None, plots=None, force=False, params=None):
    """``gnc-sym simulate uav-mission``: fly the mission, summarise it (issue-25 contract).

    ``--steps`` does not apply (the run lasts as long as the mission). Returns
    ``{"simulate": {"scenario", "params", "waypoints_reached", "max_cross_track_m",
    "rms_cross_track_m", "max_altitude_error_m", "max_roll_deg", "saturated_fraction", "gains",
    "poles"}}``; files written (``--out`` CSV, ``--plots`` PNGs) are named on stderr.
    """
    import sys

    if steps is not None:
        raise ParameterError("steps", "does not apply to uav-mission (the run lasts the mission)",
                             steps)
    P = _resolve(params)
    if out is not None:
        check_output_file(out, force)
    if plots is not None:
        folder = prepare_out_dir(plots, force, create=False)
    r = run(P)
    m = r.metrics
    summary = {"scenario": "uav-mission", "params": dict(P),
               **{k: m[k] for k in ("waypoints_reached", "max_cross_track_m", "rms_cross_track_m",
                                    "max_altitude_error_m", "max_roll_deg",
                                    "saturated_fraction")},
               "gains": flown_gains(r.design), "poles": flown_poles(r.design)}
    files = []
    if out is not None:
        files.append(str(r.result.to_csv(out, force=force)))
    if plots is not None:
        files += plot(r, prepare_out_dir(folder, force=True))
    for f in files:
        print(f"written: {f}", file=sys.stderr)
    return {"simulate": summary}


#: The loops the mission flies (the rudder is the yaw damper, the pitch holds the altitude).
FLOWN_LOOPS = ("roll", "course", "pitch", "altitude", "airspeed_throttle")


def flown_gains(des):
    """The gains of the loops the mission flies, and the yaw damper's k_r, p_wo."""
    skip = ("k_p_beta", "k_i_beta", "k_p_V2", "k_i_V2")
    return {**{k: v for k, v in des.gains.items() if k not in skip},
            "k_r": des.params["k_r"], "p_wo": des.params["p_wo"]}


def flown_poles(des):
    """The predicted closed-loop poles of the loops the mission flies."""
    return {k: des.poles[k] for k in FLOWN_LOOPS}


def text(summary):
    """``gnc-sym simulate uav-mission`` without ``--json``: the summary for a reader."""
    s = summary["simulate"]
    P = s["params"]
    lines = [f"uav-mission at Va = {P['Va']:g} m/s, wind ({P['wind_n']:g}, {P['wind_e']:g}) m/s, "
             f"gusts {P['gust']} (seed {P['seed']:g})",
             f"  waypoints reached: {s['waypoints_reached']} of {len(WAYPOINTS) - 1}",
             f"  path error: max {s['max_cross_track_m']:.3g} m, rms {s['rms_cross_track_m']:.3g} m",
             f"  altitude error: max {s['max_altitude_error_m']:.3g} m; roll: max "
             f"{s['max_roll_deg']:.3g} deg",
             "  saturated (fraction of time): " + ", ".join(
                 f"{k} {v:.3g}" for k, v in s["saturated_fraction"].items()),
             "  gains: " + ", ".join(f"{k} = {v:.5g}" for k, v in s["gains"].items())]
    for k, v in s["poles"].items():
        lines.append(f"  {k} poles: " + ", ".join(f"{complex(z):.4g}" for z in v))
    return "\n".join(lines)


def plot(r, folder):
    """The figures a pilot looks at: ground track with the path, altitude, airspeed, roll, course
    error, and every command against its limits; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res, des, P = r.result, r.design, r.P
    X = res.x
    n = len(np.asarray(res.outputs["e_path"]))
    col = {s: X[:n, i] for i, s in enumerate(res.names)}
    t = np.arange(n) * P["h"]
    out = []
    fig, ax = plt.subplots(figsize=(6, 6))
    pts = _path_points(r.path)
    ax.plot(pts[:, 1], pts[:, 0], "k--", lw=1, label="path (lines and fillets)")
    ax.plot(col["p_e"], col["p_n"], "C0", lw=1.5, label="flown")
    wp = np.array(WAYPOINTS)
    ax.plot(wp[:, 1], wp[:, 0], "ks", ms=5, label="waypoints")
    ax.set_xlabel("East (m)")
    ax.set_ylabel("North (m)")
    ax.set_aspect("equal")
    ax.legend(loc="best")
    ax.set_title(f"Ground track, Va = {P['Va']:g} m/s, wind ({P['wind_n']:g}, {P['wind_e']:g}) "
                 f"m/s, gusts {P['gust']}")
    out.append(str(savefig_atomic(fig, folder / "ground_track.png", force=True)))
    plt.close(fig)

    fig, axs = plt.subplots(5, 1, figsize=(8, 11), sharex=True)
    axs[0].plot(t, col["h"], label="altitude h")
    axs[0].plot(t, res.outputs["h_c"], "k--", label="command h_c")
    axs[0].set_ylabel("m")
    axs[1].plot(t, res.outputs["V_a"], label="airspeed V_a")
    axs[1].plot(t, res.outputs["V_g"], label="ground speed V_g")
    axs[1].axhline(P["Va"], color="k", ls="--", label="command")
    axs[1].set_ylabel("m/s")
    axs[2].plot(t, np.degrees(col["phi"]), label="roll phi")
    axs[2].plot(t, np.degrees(res.outputs["phi_c"]), "k--", lw=0.8, label="command phi_c")
    for s in (1, -1):
        axs[2].axhline(s * P["phi_max_deg"], color="r", ls=":", label="limit" if s > 0 else None)
    axs[2].set_ylabel("deg")
    axs[3].plot(t, np.degrees(ssa(np.asarray(res.outputs["chi_c"])
                                  - np.asarray(res.outputs["chi"]))), label="course error")
    axs[3].set_ylabel("deg")
    axs[4].plot(t, res.outputs["e_path"], label="path error (e_py / d - rho)")
    axs[4].set_ylabel("m")
    axs[4].set_xlabel("time (s)")
    for a in axs:
        a.legend(loc="upper right", fontsize=8)
        a.grid(alpha=0.3)
    out.append(str(savefig_atomic(fig, folder / "states.png", force=True)))
    plt.close(fig)

    fig, axs = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    for a, (name, lim) in zip(axs, ACTUATORS.items()):
        u = np.asarray(res.outputs[name])
        if lim is None:
            a.plot(t, u, label=name)
            a.axhline(0, color="r", ls=":", label="limits 0, 1")
            a.axhline(1, color="r", ls=":")
            a.set_ylabel("throttle")
        else:
            a.plot(t, np.degrees(u), label=name)
            for s in (1, -1):
                a.axhline(s * math.degrees(des.params[lim]), color="r", ls=":",
                          label=f"limit {lim}" if s > 0 else None)
            a.set_ylabel("deg")
        a.legend(loc="upper right", fontsize=8)
        a.grid(alpha=0.3)
    axs[-1].set_xlabel("time (s)")
    out.append(str(savefig_atomic(fig, folder / "commands.png", force=True)))
    plt.close(fig)
    return out


def _path_points(pm, ds=2.0):
    pts = []
    prev = None
    for s in pm.segments:
        if s["kind"] == "line":
            L = float(np.linalg.norm(s["z"] - s["r"]))
            k = np.linspace(0, 1, max(int(L / ds), 2))[:, None]
            pts.append(s["r"][:2] + k * (s["z"][:2] - s["r"][:2]))
        else:
            a0 = math.atan2(prev[1] - s["c"][1], prev[0] - s["c"][0])
            a1 = math.atan2(s["z"][1] - s["c"][1], s["z"][0] - s["c"][0])
            sweep = (s["lam"] * (a1 - a0)) % (2 * math.pi)
            a = a0 + s["lam"] * np.linspace(0, sweep, 60)
            pts.append(s["c"][:2] + s["rho"] * np.column_stack([np.cos(a), np.sin(a)]))
        prev = s["z"]
    return np.vstack(pts)


def sweep_problem(steps=None, params=None):
    """``gnc-sym montecarlo uav-mission``: the mission over Dryden gust seeds (default moderate
    gusts, a 5 m/s cross wind), the gusts generated inside the compiled step
    (:func:`mission_loop` with ``gusts_inside``), metrics kept by running accumulators:
    ``max_cross_track_m`` (largest |path error|), ``max_altitude_error_m``, ``segment_final``
    (the path segment at the end: ``len(path) - 1`` when the last leg was reached)."""
    from gnc_sym.sweep import SweepProblem, Uniform

    P = {"wind_e": 5.0, "gust": "moderate", **dict(params or {})}
    s = setup(P, gusts_inside=True)
    P, loop = s.P, s.loop
    step = loop.step(P["h"], hold=list(ACTUATORS), name="uav_mission_mc_step")
    errors = ca.Function("uav_errors", [loop.x, loop.p],
                         [loop.signal("e_path"), loop.sym("h") - loop.signal("h_c")])

    def error(k):   # |path error| (k = 0) or |altitude error| (k = 1) after the step, by name
        return lambda x, xn, p: ca.fabs(errors(ca.vertcat(*[xn[n] for n in loop.state_names]),
                                               ca.vertcat(*[p[n] for n in loop.param_names]))[k])

    accumulate = {"max_cross_track_m": ("max", error(0)), "max_altitude_error_m": ("max", error(1))}

    def metrics(z, p):
        return {"max_cross_track_m": z["max_cross_track_m"],
                "max_altitude_error_m": z["max_altitude_error_m"], "segment_final": z["segment"]}

    Vg_min = P["Va"] - math.hypot(P["wind_n"], P["wind_e"])
    N = int(steps) if steps else int(math.ceil((_path_length(s.path) / Vg_min * 1.1 + 20.0)
                                               / P["h"]))
    return SweepProblem(name="uav_mission", step=step, x0=dict(s.x0), N=N,
                        params={"Va": P["Va"]}, metrics=metrics, accumulate=accumulate,
                        vary={"seed": Uniform(0.0, 1.0e6)}, worst="max_cross_track_m",
                        units={"max_cross_track_m": "m", "max_altitude_error_m": "m",
                               "segment_final": ""})


def fmu_system(params=None):
    """The mission loop as an FMU system (:meth:`gnc_sym.fmu.FmuSystem.from_model`): the 17
    states, the path segment and the actuator commands as sampled states (held over the step, as
    in :func:`run`), the six wind inputs (steady wind NED, gusts body axes), every gain, limit
    and aircraft figure a parameter; started at :func:`setup`'s start state."""
    from gnc_sym.fmu import FmuSystem

    s = setup(params)
    return FmuSystem.from_model(s.loop, s.P["h"], x0=s.x0, hold=list(ACTUATORS), step_name="dt",
                                params={"Va": s.P["Va"]}, name="uav_mission")


SCENARIOS = {"uav-mission": SimpleNamespace(simulate=simulate, params=PARAMS, text=text,
                                            text_params=TEXT_PARAMS, steps_apply=False,
                                            doc=__doc__.splitlines()[0])}
