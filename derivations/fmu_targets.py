"""FMU targets of ``gnc-sym fmu``: the ship mission loop, the ship autopilot, the UAV altitude loop.

Each target builds a :class:`gnc_sym.fmu.FmuSystem` from the same expressions the toolkit
simulates, with the parameters by the names of the scenario's ``--set`` options:

- ``ship-waypoints``: the closed loop of :mod:`gnc_sym.derivations.ship_scenarios` (DESIGN.md
  contract) — continuous states N, E, ψ, r of :func:`gnc_sym.models.ship.path_following`; sampled
  states ``waypoint`` (circle of acceptance R, checked at each sample before the guidance) and
  ``delta`` (the LOS + PD rudder of :func:`ship_scenarios.autopilot_law`, held over the step);
  parameters T, K, U, Delta, R, zeta, omega_b, delta_max_deg and the step h. The PD gains are
  computed inside the FMU from T, K, ζ, ω_b (:func:`pd_gains_expr`), so a changed T retunes the
  autopilot exactly as ``gnc-sym simulate --set T=...`` does.
- ``ship-autopilot``: the LOS + PD law alone, inputs N, E, psi, r and the active leg
  N_k, E_k, N_k1, E_k1, output delta (no states: a feed-through FMU).
- ``uav-altitude``: the backstepping closed loop of :func:`gnc_sym.derivations.problem2.closed_loop`
  (14 states, outputs the four controls), the controller's internal model equal to the plant's;
  parameters the loop's gains and the aircraft's coefficients by their model names; ``Va`` is
  fixed at export (``--set Va=..``: it sets the trim start state, V_ref and delta_t0).

:data:`TARGETS` is the registry (name -> builder(params) -> FmuSystem): a new vehicle (e.g. the
Mariner) is one entry.

[F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., 2021.
"""
from __future__ import annotations

import math

import casadi as ca

from gnc_sym.errors import ParameterError
from gnc_sym.fmu import FmuSystem, Parameter, Rule, Signal
from gnc_sym.guidance import WaypointManager
from gnc_sym.io import check_ranges, resolve_params

__all__ = ["TARGETS", "pd_gains_expr", "ship_waypoints", "ship_autopilot", "uav_altitude",
           "uav_mission",
           "build", "export_autopilot_struct", "CODEGEN"]

#: Model identifiers of the targets (C prefixes).
IDENTIFIERS = {"ship-waypoints": "ship_waypoints", "ship-autopilot": "ship_autopilot",
               "uav-altitude": "uav_altitude", "uav-mission": "uav_mission"}


def pd_gains_expr(T, K, zeta, omega_b):
    """PD heading gains as CasADi expressions of the design parameters (exam 1f; [F21] §15.3).

    The same functions as the numeric design, on symbols: ω_n from the bandwidth
    (:func:`gnc_sym.design.omega_n_from_bandwidth`), then K_p = T ω_n²/K, K_d = (2ζω_nT − 1)/K
    (:func:`gnc_sym.models.ship.nomoto_pd_gains`). Returns (omega_n, Kp, Kd).
    """
    from gnc_sym.design import omega_n_from_bandwidth
    from gnc_sym.models import ship

    wn = omega_n_from_bandwidth(zeta, omega_b)
    Kp, Kd = ship.nomoto_pd_gains(T, K, zeta, wn)
    return wn, Kp, Kd


def _design_params(spec, names, P):
    """(symbols, Parameter list) for the scenario parameters ``names`` with values ``P``."""
    syms = {n: ca.SX.sym(n) for n in names}
    plist = [(syms[n], Parameter(n, P[n], spec[n][2], spec[n][1], spec[n][3])) for n in names]
    return syms, plist


def _range_rules(S, ranges):
    """The scenario's physical ranges (``RANGES``, as ``simulate`` checks them) as FMU rules
    on the parameter symbols ``S``: lo <= |p| <= hi, checked by the FMU itself at
    fmi2EnterInitializationMode and whenever a tunable parameter is set."""
    out = []
    for n, (lo, hi, unit, why) in ranges.items():
        if n in S:
            a = ca.fabs(S[n])
            out.append(Rule(n, ca.fmin(a - lo * (1 - 1e-12), hi * (1 + 1e-12) - a),
                            f"must satisfy {lo:g} <= |{n}| <= {hi:g}{' ' + unit if unit else ''} "
                            f"({why})"))
    return out


def _zeta_rule(S):
    wn = pd_gains_expr(S["T"], S["K"], S["zeta"], S["omega_b"])[0]
    return Rule("zeta", 2 * S["zeta"] * wn * S["T"] - 1,
                "the PD design needs 2 zeta omega_n T > 1 (else K_d has the wrong sign)")


def ship_waypoints(params=None):
    """The ``ship-waypoints`` closed loop as an FmuSystem (see the module text).

    ``params``: start values by the scenario's names (checked: names, domains, R shorter than
    every leg, the PD design realisable).
    """
    from gnc_sym.derivations import ship_scenarios as sc
    from gnc_sym.models import ship

    P = check_ranges(resolve_params(sc.PARAMS, params), sc.RANGES)   # as simulate refuses
    wpm = WaypointManager(sc.WAYPOINTS, P["R"], cyclic=True, name="R")  # checks R on the path
    model = ship.path_following()
    N, E, psi, r = (model.sym(n) for n in ("N", "E", "psi", "r"))
    names = [n for n in sc.PARAMS if n != "h"]
    S, plist = _design_params(sc.PARAMS, [n for n in names if n not in ("T", "K", "U")], P)
    for n in ("T", "K", "U"):  # the plant's own parameter symbols, by name
        v = model.var(n)
        S[n] = v.sym
        plist.append((v.sym, Parameter(n, P[n], sc.PARAMS[n][2], sc.PARAMS[n][1], sc.PARAMS[n][3])))
    plist.sort(key=lambda sp: names.index(sp[1].name))
    wp, delta = ca.SX.sym("waypoint"), ca.SX.sym("delta")
    # the waypoint manager with a run-time radius: the same branch-free switch, R a symbol
    wpm.R = S["R"]
    wp_plus = wpm.update(wp, N, E)
    a, b = wpm.segment(wp_plus)
    _wn, Kp, Kd = pd_gains_expr(S["T"], S["K"], S["zeta"], S["omega_b"])
    dmax = S["delta_max_deg"] * (math.pi / 180.0)
    delta_c = sc.autopilot_law([N, E, psi, r], a, b, Kp, Kd, S["Delta"], dmax)[0]
    xdot = ca.substitute(model.f_expl_expr, model.u, delta)
    legs = float(min(wpm.legs))
    N0, E0 = sc.WAYPOINTS[0]
    xc = [(model.sym(v.name), Signal(v.name, v.unit, v.doc, s))
          for v, s in zip(model.states, (N0, E0, 0.0, 0.0))]
    xd = [(wp, Signal("waypoint", "", "index of the active waypoint (0-3), cyclic", 1.0)),
          (delta, Signal("delta", "rad", "rudder angle held over the step (LOS + PD)", 0.0))]
    rules = [Rule("R", legs - S["R"], f"must be shorter than every leg (the shortest is {legs:g} m)"),
             _zeta_rule(S), *_range_rules(S, sc.RANGES)]
    return FmuSystem("ship_waypoints", xc, xd, [], plist, xdot, sample=ca.vertcat(wp_plus, delta_c),
                     h=P["h"], step_name="h", rules=rules, stop_time=sc.DEFAULT_STEPS * P["h"],
                     description="ship-waypoints: Nomoto ship, LOS guidance, PD autopilot, "
                                 "circle-of-acceptance waypoint switching (gnc_sym)")


def ship_autopilot(params=None):
    """The LOS + PD autopilot as a feed-through FmuSystem: (N, E, psi, r, N_k, E_k, N_k1, E_k1) -> delta.

    δ = sat(−K_p ssa(ψ − ψ_d) − K_d r), ψ_d = χ_p + atan(−y_e/Δ) for the leg from (N_k, E_k) to
    (N_k1, E_k1) (:func:`ship_scenarios.autopilot_law`), gains from T, K, zeta, omega_b.
    """
    from gnc_sym.derivations import ship_scenarios as sc

    names = ["T", "K", "zeta", "omega_b", "Delta", "delta_max_deg"]
    spec = {n: sc.PARAMS[n] for n in names + ["h"]}
    P = check_ranges(resolve_params(spec, params), sc.RANGES)
    S, plist = _design_params(spec, names, P)
    units = {"N": "m", "E": "m", "psi": "rad", "r": "rad/s", "N_k": "m", "E_k": "m",
             "N_k1": "m", "E_k1": "m"}
    docs = {"N": "measured north position", "E": "measured east position",
            "psi": "measured heading", "r": "measured yaw rate",
            "N_k": "north of the previous waypoint", "E_k": "east of the previous waypoint",
            "N_k1": "north of the active waypoint", "E_k1": "east of the active waypoint"}
    U = {n: ca.SX.sym(n) for n in units}
    _wn, Kp, Kd = pd_gains_expr(S["T"], S["K"], S["zeta"], S["omega_b"])
    dmax = S["delta_max_deg"] * (math.pi / 180.0)
    delta = sc.autopilot_law([U["N"], U["E"], U["psi"], U["r"]],
                             ca.vertcat(U["N_k"], U["E_k"]), ca.vertcat(U["N_k1"], U["E_k1"]),
                             Kp, Kd, S["Delta"], dmax)[0]
    u = [(U[n], Signal(n, units[n], docs[n], 0.0)) for n in units]
    u[6] = (U["N_k1"], Signal("N_k1", "m", docs["N_k1"], 2000.0))   # a valid leg at the start
    return FmuSystem("ship_autopilot", [], [], u, plist, ca.SX(0, 1),
                     y=[(delta, Signal("delta", "rad", "rudder angle (LOS + PD, saturated)"))],
                     h=P["h"], step_name="h", rules=[_zeta_rule(S), *_range_rules(S, sc.RANGES)],
                     description="ship-autopilot: LOS guidance and PD heading autopilot (gnc_sym)")


def uav_altitude(params=None):
    """The UAV backstepping altitude loop (problem 2) as an FmuSystem (see the module text).

    Parameters by name: the scenario's ``k1``, ``k2``, ``h_d`` and the loop settings of
    :data:`problem2.LOOP_P`, the aircraft's coefficients by their model names (plant and the
    controller's internal model are one parameter each: the nominal loop), the step ``dt``;
    ``Va`` (export only) fixes the trim.
    """
    from gnc_sym.derivations import problem2 as p2
    from gnc_sym.models import uav

    params = dict(params or {})
    model = uav.uav_model()
    loop_names = list(p2.LOOP_P)
    known = set(p2.PARAMS) | set(loop_names) | set(model.param_names) | {"dt"}
    for k in params:
        if k not in known:
            raise ParameterError(k, "unknown parameter of uav-altitude (known: Va, dt, "
                                    f"{', '.join(loop_names)} and the aircraft's coefficients)")
    top = check_ranges(resolve_params(p2.PARAMS, {k: v for k, v in params.items()
                                                  if k in p2.PARAMS}), p2.RANGES)
    dt = resolve_params({"dt": (p2.LOOP["dt"], "positive", "s", "")},
                        {k: v for k, v in params.items() if k == "dt"})["dt"]
    tr = uav.trim(top["Va"], model=model, h=p2.LOOP["h0"])
    loop_defaults = {n: p2.LOOP[n] for n in loop_names if n in p2.LOOP}
    loop_defaults.update(k1=top["k1"], k2=top["k2"], h_d=top["h_d"], V_ref=top["Va"],
                         delta_t0=float(tr.delta_t))
    positive = {"k1", "k2", "h_d", "V_ref", "hdot_max", "k_ref", "delta_e_max"}
    loop_spec = {n: (loop_defaults[n], "positive" if n in positive else "real", "", "")
                 for n in loop_names}
    loop_vals = resolve_params(loop_spec, {**{k: v for k, v in params.items() if k in loop_spec
                                              and k not in p2.PARAMS},
                                           **{k: top[k] for k in ("k1", "k2", "h_d")}})
    model_vals = dict(zip(model.param_names, model.param_values(
        {k: v for k, v in params.items() if k in model.param_names})))
    cl = p2.closed_loop()
    n_p = cl["n_p"]
    x = ca.SX.sym("x", len(cl["names"]))
    pm = [ca.SX.sym(n) for n in model.param_names]
    pl = [ca.SX.sym(n) for n in loop_names]
    P = ca.vertcat(*pm, *pm, *pl)  # p_true = p_ctrl: one parameter per coefficient
    assert P.numel() == 2 * n_p + len(loop_names)
    xdot = cl["rhs"](x, P)
    u_ctrl = cl["control"](x, P)[0]
    units = {v.name: (v.unit, v.doc) for v in model.states}
    units.update(xi_V=("m", "integral of the airspeed error"), h_ref=("m", "filtered reference"))
    x0 = list(tr.x) + [0.0, p2.LOOP["h0"]]
    xc = [(x[i], Signal(n, units[n][0], units[n][1], float(x0[i]))) for i, n in enumerate(cl["names"])]
    plist = [(s, Parameter(v.name, model_vals[v.name], v.unit, v.domain, v.doc))
             for s, v in zip(pm, model.params)]
    unit_of = {"k1": "1/s", "k2": "1/s", "h_d": "m", "V_ref": "m/s", "delta_e_max": "rad"}
    plist += [(s, Parameter(n, loop_vals[n], unit_of.get(n, ""), loop_spec[n][1],
                            f"loop setting {n} (problem 2)")) for s, n in zip(pl, loop_names)]
    y = [(u_ctrl[i], Signal(v.name, v.unit, v.doc)) for i, v in enumerate(model.inputs)]
    return FmuSystem("uav_altitude", xc, [], [], plist, xdot, y=y, h=dt, step_name="dt",
                     stop_time=p2.LOOP["T"],
                     description=f"uav-altitude: backstepping altitude loop of problem 2 at "
                                 f"Va = {top['Va']:g} m/s (gnc_sym)")


def mariner(params=None):
    """The Mariner-class nonlinear manoeuvring model (:func:`gnc_sym.models.mariner.mariner`) as
    an FMU: states u, v, r, N, E, psi, delta, input the rudder command delta_c, every
    hydrodynamic derivative a tunable parameter; RK4 with h = 0.1 s (the manoeuvres' step),
    started at straight motion at U0 (u = v = r = 0 are perturbations)."""
    from gnc_sym.derivations.mariner import RANGES
    from gnc_sym.models.mariner import mariner as mariner_model

    m = mariner_model()
    check_ranges(dict(params or {}), {k: v for k, v in RANGES.items() if k in m.param_names})
    return FmuSystem.from_model(m, 0.1, params=params)


def uav_mission(params=None):
    """The ``uav-mission`` loop (:func:`gnc_sym.derivations.uav_mission.fmu_system`): Aerosonde
    with wind inputs, successive-loop-closure autopilot, fillet path manager; the scenario's
    ``--set`` values fix the design and the path at export."""
    from gnc_sym.derivations import uav_mission

    return uav_mission.fmu_system(params)


#: name -> builder(params) -> FmuSystem. Add a vehicle with one line.
TARGETS = {
    "uav-mission": uav_mission,
    "ship-waypoints": ship_waypoints,
    "ship-autopilot": ship_autopilot,
    "uav-altitude": uav_altitude,
    "mariner": mariner,
}


def export_autopilot_struct(out_dir, force=False):
    """``gnc-sym codegen ship-autopilot-struct``: the LOS + PD law as C with a struct API.

    ``ship_autopilot_step(const ship_autopilot_in*, ship_autopilot_out*, const
    ship_autopilot_params*)`` with the inputs of :func:`ship_autopilot`, parameters T, K, zeta,
    omega_b, Delta, delta_max_deg at run time (defaults in ``ship_autopilot_params_default()``),
    gains computed inside (:func:`pd_gains_expr`); :func:`gnc_sym.cexport.export_struct_api`.
    ``make -C DIR check`` builds with ``-std=c99 -Wall -Wextra -Werror -pedantic`` and runs
    ``test_ship_autopilot``, which compares the C with values computed here by the numeric
    design (:func:`ship_scenarios.pd_gains`, :func:`ship_scenarios.autopilot_law`).
    """
    from gnc_sym.cexport import export_struct_api
    from gnc_sym.derivations import ship_scenarios as sc

    system = ship_autopilot()
    f = ca.Function("ship_autopilot_law", [system.sym_u, system.sym_p], [system.y_expr])
    inputs = [(s.name, s.unit, s.doc) for _, s in system.u]
    outputs = [(s.name, s.unit, s.doc) for _, s in system.y]
    params = [(q.name, q.default, q.unit, q.doc) for _, q in system.p]
    defaults = [q.default for _, q in system.p]
    cases = []
    for x, prm in (((100.0, 50.0, 0.0, 0.001, 0, 0, 2000, 0), {}),
                   ((1990.0, 20.0, 1.5, 0.02, 2000, 0, 2000, 2000), {}),
                   ((0.0, 1000.0, 3.1, 0.0, 0, 2000, 0, 0), {"T": 30.0, "omega_b": 0.2}),
                   ((-500.0, 300.0, -3.0, -0.01, 2000, 2000, 0, 2000), {"delta_max_deg": 20.0}),
                   ((700.0, -40.0, 0.2, 0.01, 0, 0, 2000, 0), {"K": -0.07, "zeta": 0.8,
                                                               "Delta": 150.0})):
        v = dict(zip([q.name for _, q in system.p], defaults), **prm)
        _wn, Kp, Kd = sc.pd_gains(v["T"], v["K"], v["zeta"], v["omega_b"])
        d = sc.autopilot_law(x[:4], x[4:6], x[6:8], Kp, Kd, v["Delta"],
                             math.radians(v["delta_max_deg"]))[0]
        cases.append((x, [v[q.name] for _, q in system.p], [float(d)]))
    return export_struct_api(out_dir, "ship_autopilot", f, inputs, outputs, params, cases,
                             force=force)


#: Standalone C exports (``gnc-sym codegen``), docs/PROTOCOL.md.
CODEGEN = {"ship-autopilot-struct": export_autopilot_struct}


def build(target, params=None):
    """The FmuSystem of ``target`` with start values ``params``; unknown target: ParameterError."""
    if target not in TARGETS:
        raise ParameterError("target", f"must be one of {', '.join(sorted(TARGETS))}", target)
    return TARGETS[target](params)
