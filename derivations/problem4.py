"""Problem 4 — the five YES/NO concept checks, each answered by an experiment on the models.

- 4a natural roll and pitch periods T = 2π √((I + A)/(ρ g ∇ GM)) of the Otter USV, light and
  loaded ([F21] Ch. 4; MSS ``otter.m``), and what the sea state does (ERRATA 24): nothing in the
  formula, but an indirect effect through the frequency-dependent added mass A44(ω);
- 4b rudder lift at zero ship speed in a propeller slipstream (actuator-disc momentum theory);
- 4c the Nomoto heading loop with a constant input (wind-moment) disturbance, PD vs PID, simulated
  (RK4 ``mapaccum``) and compared with the closed form e_ss = d/K_p (ERRATA 23 for eq. 47), plus
  the other reading (an additive output step, rejected by PD);
- 4d an added-mass matrix moved to another origin, M_A' = Hᵀ(r) M_A H(r);
- 4e the Munk moment of a finless torpedo hull: the engine's linearisation (exact Jacobians) has an
  eigenvalue with positive real part.

The models are in :mod:`gnc_sym.models.ship_hydro` (hydrostatics, added mass, rudder, Munk model)
and :mod:`gnc_sym.models.ship` (Nomoto). Units are SI (angles in rad unless a name ends in _deg).

References
----------
[F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley 2021.
See :mod:`gnc_sym.models.ship_hydro` for the other references.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import sympy as sp

from gnc_sym.control import pd_heading
from gnc_sym.errors import DesignError, ParameterError, SimulationError
from gnc_sym.io import Result, check_ranges, resolve_params
from gnc_sym.model import Model, interconnect
from gnc_sym.models import ship, ship_hydro as hydro
from gnc_sym.simulate import rk4_step, simulate

__all__ = ["PARAMS", "solve", "periods_4a", "rudder_4b", "nomoto_heading_loop", "nomoto_gains",
           "disturbance_4c", "added_mass_4d", "munk_4e"]

#: ``--set`` parameters of Problem 4: name -> (default, domain, unit, doc).
TITLE = "Problem 4 — Concept checks"

PARAMS = {
    "payload_4a": (45.0, "nonnegative", "kg", "Otter USV payload of the loaded condition (<= 45)"),
    "thrust_4b": (2.5e5, "positive", "N", "bollard thrust of the propeller ahead of the rudder"),
    "D_prop_4b": (2.6, "positive", "m", "propeller diameter"),
    "A_R_4b": (5.0, "positive", "m^2", "rudder area (all of it in the slipstream)"),
    "delta_deg_4b": (20.0, "positive", "deg", "rudder angle (pre-stall, <= 30)"),
    "d_4c": (math.radians(2.0), "nonzero", "rad", "constant rudder-equivalent wind disturbance"),
    "omega_n_4c": (0.1, "positive", "rad/s", "natural frequency of the PD/PID heading loop"),
    "U_4e": (1.5, "positive", "m/s", "forward speed of the torpedo hull"),
}

#: Physically sensible magnitudes, checked up front (gnc_sym.io.check_ranges).
RANGES = {
    "thrust_4b": (1e-3, 1e8, "N", "a propeller's bollard thrust"),
    "D_prop_4b": (1e-3, 100.0, "m", "a propeller diameter"),
    "A_R_4b": (1e-6, 1e4, "m^2", "a rudder area"),
    "d_4c": (1e-9, math.pi / 2, "rad", "a rudder-equivalent disturbance"),
    "omega_n_4c": (1e-4, 100.0, "rad/s", "a heading-loop natural frequency"),
    "U_4e": (1e-3, 1e3, "m/s", "a hull's forward speed"),
}

#: Fixed data of the experiments (not user parameters), with their sources.
RUDDER_ASPECT_RATIO = 1.6   # effective aspect ratio Λ of a typical spade rudder ([MT22])
A44_MODEL = {"A0_frac": 0.5, "omega_r": 8.0, "zeta_r": 0.7}  # illustrative 2nd-order A44(ω) kernel
SEA_STATES = {"short chop (T_p = 1 s)": 2 * math.pi / 1.0, "swell (T_p = 4 s)": 2 * math.pi / 4.0}
H_4C, T_END_4C = 0.5, 3000.0  # RK4 step (s) and length (s) of the 4c simulations
BACKEND = "c"                  # generated C (falls back to the CasADi VM without a compiler)


# ------------------------------------------------------------------------------------------- 4a
def _resonance(inertia, restoring, added_of_omega, inputs):
    """:func:`gnc_sym.models.ship_hydro.natural_period_fixed_point` through the verified result
    cache (keyed on ``inputs``, everything ``added_of_omega`` is made of): a stored (T, ω) is used
    only when ω² (I + A(ω)) = C holds there again to 1e-10 C and T = 2π/ω."""
    from gnc_sym.resultcache import cached

    def check(v):
        T, w = v
        resid = w ** 2 * (inertia + added_of_omega(w)) - restoring
        return w > 0 and T == 2 * math.pi / w and abs(resid) <= 1e-10 * abs(restoring)

    return cached("problem4.resonance", inputs,
                  lambda: hydro.natural_period_fixed_point(inertia, restoring, added_of_omega),
                  check)


def periods_4a(payload):
    """4a: natural roll/pitch periods of the Otter USV, light (m_p = 0) and with ``payload`` kg.

    T = 2π √((I + A)/(ρ g ∇ GM)) ([F21] Ch. 4, §4.3) via
    :func:`gnc_sym.models.ship_hydro.otter_load_condition`; each period is re-derived from the
    eigenvalues ±iω of the engine's linearisation of :func:`~gnc_sym.models.ship_hydro.roll_pitch_model`.
    The sea state (ERRATA 24) enters only through A44(ω): with the kernel of
    :func:`~gnc_sym.models.ship_hydro.radiation_added_mass` the period 2π √((I + A44(ω_p))/C44)
    taken at the peak frequency ω_p of two sea states differs, while the resonance
    ω² (I + A44(ω)) = C44 (:func:`~gnc_sym.models.ship_hydro.natural_period_fixed_point`) has no
    sea-state input at all.

    Returns
    -------
    dict
        ``light``, ``loaded`` (hydrostatics and periods, s), ``eigen_periods`` (s, from the
        linearisation), ``sea_state`` (the A44(ω) experiment) and ``period_change`` (s).
    """
    light, loaded = hydro.otter_load_condition(0.0), hydro.otter_load_condition(payload)
    rp = hydro.roll_pitch_model()
    eig = {}
    for name, c in (("light", light), ("loaded", loaded)):
        ss = rp.linearise(p={"I44": c["I_x"] + c["A44"], "I55": c["I_y"] + c["A55"],
                             "C44": c["C44"], "C55": c["C55"]})
        w = np.sort(np.abs(np.linalg.eigvals(ss.A[:2, :2]).imag))[-1], \
            np.sort(np.abs(np.linalg.eigvals(ss.A[2:, 2:]).imag))[-1]
        eig[name] = {"T_roll": 2 * math.pi / w[0], "T_pitch": 2 * math.pi / w[1]}
    sea = {}
    for name, c in (("light", light), ("loaded", loaded)):
        A_inf, A_0 = c["A44"], A44_MODEL["A0_frac"] * c["I_x"]

        def A_of(w, A_inf=A_inf, A_0=A_0):
            return hydro.radiation_added_mass(w, A_inf, A_0, A44_MODEL["omega_r"],
                                              A44_MODEL["zeta_r"])[0]
        T_fp, w_fp = _resonance(c["I_x"], c["C44"], A_of,
                                {"I": c["I_x"], "C": c["C44"], "A_inf": A_inf, "A_0": A_0,
                                 "kernel": dict(A44_MODEL)})
        at_peak = {s: {"omega_p": wp, "A44": A_of(wp),
                       "T_roll": hydro.natural_period(c["I_x"], A_of(wp), c["C44"])}
                   for s, wp in SEA_STATES.items()}
        sea[name] = {"A44_inf": A_inf, "A44_0": A_0, "T_roll_constant_A": c["T_roll"],
                     "T_roll_resonance": T_fp, "omega_resonance": w_fp, "at_sea_state_peak": at_peak}
    return {"light": light, "loaded": loaded, "eigen_periods": eig, "sea_state": sea,
            "A44_kernel": dict(A44_MODEL),
            "period_change": {"T_roll": loaded["T_roll"] - light["T_roll"],
                              "T_pitch": loaded["T_pitch"] - light["T_pitch"]}}


# ------------------------------------------------------------------------------------------- 4b
def rudder_4b(thrust, D, area, delta):
    """4b: rudder lift at zero ship speed behind a propeller giving ``thrust`` N.

    V_s = √(V_a² + 8T/(ρπD²)) at V_a = 0 (actuator disc, far wake) and L = ½ ρ A_R C_Lα δ V_s²
    (:func:`~gnc_sym.models.ship_hydro.slipstream_speed`, :func:`~gnc_sym.models.ship_hydro.rudder_lift`).
    The rudder is taken wholly in the fully developed slipstream: an upper bound on the lift.

    Returns
    -------
    dict
        ``V_a`` (0), ``V_slip`` (m/s), ``C_L_alpha`` (1/rad), ``C_L``, ``lift`` (N), ``lift_no_propeller``
        (N, zero) and the inputs.
    """
    Vs = hydro.slipstream_speed(0.0, thrust, D)
    CLa = hydro.lift_slope(RUDDER_ASPECT_RATIO)
    return {"V_a": 0.0, "thrust": thrust, "D": D, "area": area, "aspect_ratio": RUDDER_ASPECT_RATIO,
            "delta": delta, "V_slip": Vs, "C_L_alpha": CLa, "C_L": CLa * delta,
            "lift": hydro.rudder_lift(Vs, delta, area, RUDDER_ASPECT_RATIO),
            "lift_no_propeller": hydro.rudder_lift(0.0, delta, area, RUDDER_ASPECT_RATIO)}


# ------------------------------------------------------------------------------------------- 4c
def nomoto_heading_loop():
    """4c: closed heading loop of the Nomoto ship with input and output disturbances.

    Plant ψ̇ = r, ṙ = (K(δ + d) − r)/T (the yaw rate from :func:`gnc_sym.models.ship.nomoto`
    with ``disturbance=True``, [F21] Ch. 7), i.e. ψ = K/(s(Ts + 1)) (δ + d): d a constant
    wind-moment (input) disturbance, ERRATA 23. The measured heading is y = ψ + d_out (the other
    reading of eq. 47: an additive output step). PID law ([F21] Ch. 15)

    δ = −K_p ssa(y − ψ_d) − K_d r − K_i z,   ż = y − ψ_d;

    the PD part is :func:`gnc_sym.control.pd_heading` (unsaturated), and K_i = 0 is the PD law.
    An autonomous Model (no inputs), composed by signal name (:func:`gnc_sym.model.interconnect`)
    of the Nomoto yaw model (:func:`gnc_sym.models.ship.nomoto_yaw`), a heading sensor
    (y = ψ + d_out) and the PID law (a controller with its integral state z); δ and e are outputs.

    Returns
    -------
    Model
        states ``psi`` (rad), ``r`` (rad/s), ``z`` (rad s); parameters ``T, K, d`` (from the
        Nomoto model), ``Kp`` (1), ``Kd`` (s), ``Ki`` (1/s), ``d_out`` (rad), ``psi_d`` (rad).
    """
    yaw = ship.nomoto_yaw(disturbance=True)
    sensor = Model("heading_sensor", description="y = psi + d_out")
    sensor.output("y", sensor.input("psi", unit="rad")
                  + sensor.param("d_out", 0.0, unit="rad", doc="additive output (measurement) step"),
                  unit="rad")
    pid = Model("pid_autopilot", description="delta = -Kp ssa(y - psi_d) - Kd r - Ki z, z_dot = e")
    y, r = pid.input("y", unit="rad", doc="measured heading"), pid.input("r", unit="rad/s")
    z = pid.state("z", unit="rad s", doc="integral of the heading error")
    Kp = pid.param("Kp", 1.0, unit="1", domain="nonnegative")
    Kd = pid.param("Kd", 0.0, unit="s", domain="nonnegative")
    Ki = pid.param("Ki", 0.0, unit="1/s", domain="nonnegative")
    psi_d = pid.param("psi_d", 0.0, unit="rad")
    e = y - psi_d
    pid.set_dynamics(z=e)
    pid.output("delta", pd_heading(y, psi_d, r, Kp, Kd) - Ki * z, unit="rad")
    pid.output("e", e, unit="rad")
    return interconnect([yaw, sensor, pid], name="nomoto_heading_pid", outputs=["delta", "e"],
                        description="psi = K/(s(Ts+1)) (delta + d), y = psi + d_out")


def nomoto_gains(T, K, omega_n, zeta=1.0):
    """PD/PID heading gains by pole placement on T ψ̈ + (1 + K K_d) ψ̇ + K K_p ψ = 0 ([F21] Ch. 15).

    K_p, K_d from :func:`gnc_sym.models.ship.nomoto_pd_gains` (K_p = T ω_n²/K,
    K_d = (2ζω_n T − 1)/K) at this problem's ω_n; K_i = ω_n K_p/10 (Fossen's rule for the
    integral gain). Raises :class:`DesignError` naming ``omega_n_4c`` when K_d would be negative
    (ω_n < 1/(2ζT)).
    """
    try:
        Kp, Kd = ship.nomoto_pd_gains(T, K, zeta, omega_n)
    except DesignError:
        raise DesignError(f"parameter 'omega_n_4c': the PD design needs omega_n >= 1/(2 zeta T) = "
                          f"{1 / (2 * zeta * T):.4g} rad/s (got {omega_n})") from None
    return {"Kp": Kp, "Kd": Kd, "Ki": omega_n * Kp / 10}


def disturbance_4c(d, omega_n, backend=BACKEND):
    """4c: simulate PD and PID heading control against a constant input disturbance ``d`` (rad).

    The loop of :func:`nomoto_heading_loop` is integrated by an RK4 step (a CasADi Function,
    :func:`gnc_sym.simulate.rk4_step`) run as one ``mapaccum`` (:func:`gnc_sym.simulate.simulate`),
    h = 0.5 s for 3000 s, from ψ = r = z = 0 with ψ_d = 0. Closed forms: with PD the equilibrium
    r = 0, K(δ + d) = 0 gives e_ss = d/K_p; with PID ż = 0 forces e_ss = 0. The other reading of
    eq. (47), y = ψ + d_out, is rejected by the PD loop (y → ψ_d, ψ → ψ_d − d_out).

    Returns
    -------
    dict
        gains, ``e_ss_closed_form`` (d/K_p), the simulated final errors ``e_final_PD``,
        ``e_final_PID`` (rad), the Newton equilibrium of the PD loop, the output-disturbance run,
        the closed-loop poles and the trajectories every 10 s (``t``, ``psi_PD``, ``psi_PID``,
        ``y_PD_output_dist``).
    """
    m = nomoto_heading_loop()
    T, K = m.var("T").default, m.var("K").default
    g = nomoto_gains(T, K, omega_n)
    N = int(round(T_END_4C / H_4C))
    step = rk4_step(m.f, H_4C, name="rk4_nomoto_heading_pid")
    runs = {
        "PD": {"d": d, "Kp": g["Kp"], "Kd": g["Kd"], "Ki": 0.0},
        "PID": {"d": d, "Kp": g["Kp"], "Kd": g["Kd"], "Ki": g["Ki"]},
        "PD_output_dist": {"d": 0.0, "d_out": d, "Kp": g["Kp"], "Kd": g["Kd"], "Ki": 0.0},
    }
    sims = {}
    for name, over in runs.items():
        pv = m.param_values(over)
        try:
            sims[name] = (simulate(step, np.zeros(3), N, params=pv, backend=backend,
                                   state_names=m.state_names, dt=H_4C), pv)
        except SimulationError as e:   # a loop faster than the fixed RK4 step can follow
            raise ParameterError("omega_n_4c", f"gives a loop too fast for the 4c simulation "
                                 f"(RK4, h = {H_4C:g} s): {e}", omega_n) from None
    e_ss = d / g["Kp"]
    x_eq = m.steady_state([], p=runs["PD"], x_guess=[e_ss, 0.0, 0.0], free=["psi", "r"])
    # PD: the z state is not fed back (K_i = 0), so only the (psi, r) block is the loop
    poles = {"PD": np.linalg.eigvals(m.linearise(p=runs["PD"]).A[:2, :2]),
             "PID": m.linearise(p=runs["PID"]).poles()}
    pd_o = sims["PD_output_dist"][0]
    return {
        "T": T, "K": K, "d": d, "omega_n": omega_n, **g,
        "e_ss_closed_form": e_ss,
        "e_final_PD": float(sims["PD"][0]["psi"][-1]),
        "e_final_PID": float(sims["PID"][0]["psi"][-1]),
        "delta_final_PD": float(-g["Kp"] * sims["PD"][0]["psi"][-1]),
        "psi_equilibrium_PD": float(x_eq[0]),
        "output_reading": {"d_out": d, "y_final_PD": float(pd_o["psi"][-1] + d),
                           "psi_final_PD": float(pd_o["psi"][-1])},
        "poles_PD": np.sort_complex(poles["PD"]), "poles_PID": np.sort_complex(poles["PID"]),
        "h": H_4C, "t_end": T_END_4C, "steps": N, "backend": sims["PD"][0].backend,
        # every 20th sample (10 s) is kept for the figure, to keep the JSON small
        "trajectories": {"t": sims["PD"][0].t[::20], "psi_PD": sims["PD"][0]["psi"][::20],
                         "psi_PID": sims["PID"][0]["psi"][::20],
                         "y_PD_output_dist": (pd_o["psi"] + d)[::20]},
    }


# ------------------------------------------------------------------------------------------- 4d
def added_mass_4d(a=0.8, b=0.095):
    """4d: the spheroid's added-mass matrix at its centre, moved to an origin at the nose.

    M_A = diag(−X_u̇, −Y_v̇, −Z_ẇ, 0, −M_q̇, −N_ṙ) at the centre
    (:func:`~gnc_sym.models.ship_hydro.spheroid_added_mass`); at the nose O, r_OP = (−a, 0, 0)
    from O to the centre P, M_A' = Hᵀ(r) M_A H(r) (:func:`~gnc_sym.models.ship_hydro.transform_mass_matrix`).
    The matrix changes (new couplings, larger moments), the kinetic energy of one motion does not.

    Returns
    -------
    dict
        ``M_A``, ``r``, ``M_A_moved``, ``changed`` (list of [i, j, before, after], 0-based),
        ``max_abs_change`` and ``kinetic_energy`` (J) of ν = (1, 0.2, 0.1, 0.05, 0.1, 0.3) at the
        centre and the same motion described at the nose.
    """
    s = hydro.spheroid_added_mass(a, b)
    MA = np.diag([-s["Xudot"], -s["Yvdot"], -s["Yvdot"], 0.0, -s["Nrdot"], -s["Nrdot"]])
    r = np.array([-a, 0.0, 0.0])
    MA2 = hydro.transform_mass_matrix(MA, r)
    diff = MA2 - MA
    changed = [[int(i), int(j), float(MA[i, j]), float(MA2[i, j])]
               for i, j in zip(*np.nonzero(np.abs(diff) > 1e-12 * np.abs(MA).max()))]
    nu_O = np.array([1.0, 0.2, 0.1, 0.05, 0.1, 0.3])   # motion described at the nose
    nu_P = hydro.Hmtrx(r) @ nu_O                        # the same motion at the centre
    return {"a": a, "b": b, "M_A": MA, "r": r, "M_A_moved": MA2, "changed": changed,
            "max_abs_change": float(np.abs(diff).max()),
            "kinetic_energy": {"at_centre": hydro.kinetic_energy(MA, nu_P),
                               "at_nose": hydro.kinetic_energy(MA2, nu_O)}}


# ------------------------------------------------------------------------------------------- 4e
def munk_4e(U, a=0.8, b=0.095, record=None):
    """4e: linearise the surge-sway-yaw torpedo hull at u = U, v = r = 0, with and without Munk.

    :func:`~gnc_sym.models.ship_hydro.munk_surge_sway_yaw` linearised by
    :meth:`gnc_sym.model.Model.linearise` (exact Jacobians) at the trim τ_X = −X_u U, τ_N = 0.
    The sway-yaw block is A = [[Y_v/(m − Y_v̇), −(m − X_u̇)U/(m − Y_v̇)],
    [−(X_u̇ − Y_v̇)U/(I_z − N_ṙ), N_r/(I_z − N_ṙ)]]; the Munk entry A_rv makes det A < 0, so one
    eigenvalue is real and positive ([F21] Ch. 6; the directional instability of finless bodies).

    Returns
    -------
    dict
        ``U``, the spheroid data, ``munk_coefficient`` ((X_u̇ − Y_v̇) U, kg m/s), ``A`` (3x3, states
        u, v, r), ``eigenvalues``, ``max_real_part``, ``A_no_munk``, ``eigenvalues_no_munk``,
        ``max_real_part_no_munk``.
    """
    out = {"U": U, "spheroid": hydro.spheroid_added_mass(a, b)}
    for key, munk in (("", True), ("_no_munk", False)):
        m = hydro.munk_surge_sway_yaw(munk=munk, a=a, b=b)
        Xu = m.var("Xu").default
        ss = m.linearise([U, 0.0, 0.0], [-Xu * U, 0.0], record=record if munk else None)
        ev = np.sort_complex(np.linalg.eigvals(ss.A))
        out["A" + key], out["eigenvalues" + key] = ss.A, ev
        out["max_real_part" + key] = float(ev.real.max())
        out["params" + key] = m.defaults()
    p = out["params"]
    out["munk_coefficient"] = (p["Xudot"] - p["Yvdot"]) * U
    out["states"] = ["u", "v", "r"]
    return out

def _payload_sweep():
    mps = np.linspace(0.0, hydro.OTTER["mp_max"], 46)
    conds = [hydro.otter_load_condition(mp) for mp in mps]
    return {"payload": mps, "T_roll": np.array([k["T_roll"] for k in conds]),
            "T_pitch": np.array([k["T_pitch"] for k in conds])}



# ------------------------------------------------------------------------------------ solve etc.
def _checked(params=None):
    """:func:`resolve_params` with the ranges and the joint refusals of :func:`solve`."""
    p = check_ranges(resolve_params(PARAMS, params), RANGES)
    if p["payload_4a"] > hydro.OTTER["mp_max"]:
        raise ParameterError("payload_4a", f"must be <= {hydro.OTTER['mp_max']} kg (Otter maximum)",
                             p["payload_4a"])
    if p["delta_deg_4b"] > 30.0:
        raise ParameterError("delta_deg_4b", "must be <= 30 deg (linear lift, before stall)",
                             p["delta_deg_4b"])
    return p


def _answer_4a(p, record=None):
    a = periods_4a(p["payload_4a"])
    ans = "YES" if (abs(a["period_change"]["T_roll"]) > 1e-9
                    or abs(a["period_change"]["T_pitch"]) > 1e-9) else "NO"
    if record is not None:
        I, A, C, T = sp.symbols("I A C T")
        s_, wn = sp.symbols("s omega_n")
        record.add("Undamped roll (pitch) about the equilibrium: (I + A) phi_ddot + C phi = 0, "
                   "characteristic polynomial", sp.Eq(0, (I + A) * s_ ** 2 + C),
                   "[F21] §4.3, linear restoring C = rho g V GM (a premise: the model's 1-DOF "
                   "equation)", prose=True)
        record.add("On the imaginary axis, s = j omega_n", sp.Eq(0, C - (I + A) * wn ** 2),
                   "substituted", follows="substitution", subs={s_: sp.I * wn})
        record.add("The undamped natural frequency", sp.Eq(wn, sp.sqrt(C / (I + A))),
                   "the positive root (checked by substitution)", follows="solve")
        record.add("The period is one cycle", sp.Eq(T, 2 * sp.pi / wn),
                   "definition of the period (nothing to check)", prose=True)
        general = record.add("with omega_n = sqrt(C / (I + A))",
                             sp.Eq(T, 2 * sp.pi * sp.sqrt((I + A) / C)),
                             "substituted", follows="substitution", subs={wn: sp.sqrt(C / (I + A))})
        for name in ("light", "loaded"):
            c = a[name]
            for ax, (Ik, Ak, Ck) in (("roll", ("I_x", "A44", "C44")), ("pitch", ("I_y", "A55", "C55"))):
                record.add(f"{name.capitalize()} condition, {ax}: the undamped natural period",
                           sp.Eq(T, 2 * sp.pi * sp.sqrt((I + A) / C)),
                           f"[F21] §4.3, C = rho g V GM (gnc_sym.models.ship_hydro); I = {c[Ik]:.4g}, "
                           f"A = {c[Ak]:.4g}, C = {c[Ck]:.4g}",
                           value=c[f"T_{ax}"], follows="simplify", ref=general)
                record.steps[-1].values = {I: c[Ik], A: c[Ak], C: c[Ck]}
        for ax, (Ik, Ak, Ck) in (("roll", ("I_x", "A44", "C44")), ("pitch", ("I_y", "A55", "C55"))):
            Il, Al, Cl, Ih, Ah, Ch = sp.symbols("I_light A_light C_light I_loaded A_loaded "
                                                "C_loaded")
            dT = (2 * sp.pi * sp.sqrt((Ih + Ah) / Ch)) - 2 * sp.pi * sp.sqrt((Il + Al) / Cl)
            record.add(f"The load changes the {ax} period: T_loaded - T_light",
                       sp.Eq(sp.Symbol(f"Delta_T_{ax}"), dT),
                       "loaded minus light (s); the sea state acts only through A44(omega) "
                       "(ERRATA 24)", value=a["period_change"][f"T_{ax}"])
            record.steps[-1].values = {Il: a["light"][Ik], Al: a["light"][Ak],
                                       Cl: a["light"][Ck], Ih: a["loaded"][Ik],
                                       Ah: a["loaded"][Ak], Ch: a["loaded"][Ck]}
        record.add(f"Answer: {ans}", None, "the periods differ", value=ans, prose=True)
    return {"answer": ans, "evidence": a}


def _answer_4b(p, record=None):
    b = rudder_4b(p["thrust_4b"], p["D_prop_4b"], p["A_R_4b"], math.radians(p["delta_deg_4b"]))
    ans = "YES" if b["lift"] > 0 else "NO"
    if record is not None:
        Va, Tt, D, rho, V, dl, AR = sp.symbols("V_a T D rho V_s delta A_R")
        record.add("Slipstream of the propeller at zero ship speed (actuator disc)",
                   sp.Eq(V, sp.sqrt(Va ** 2 + 8 * Tt / (rho * sp.pi * D ** 2))),
                   "momentum theory, fully developed wake (gnc_sym.models.ship_hydro.slipstream_speed)",
                   value=b["V_slip"])
        record.steps[-1].values = {Va: 0.0, Tt: b["thrust"], D: b["D"], rho: hydro.RHO}
        L = sp.Symbol("L")
        lift = hydro.rudder_lift(V, dl, AR, RUDDER_ASPECT_RATIO)
        record.add("Rudder lift in that slipstream", sp.Eq(L, lift),
                   "L = rho/2 A_R C_L_alpha delta V_s^2 (gnc_sym.models.ship_hydro.rudder_lift)",
                   value=b["lift"])
        record.steps[-1].values = {V: b["V_slip"], dl: b["delta"], AR: b["area"]}
        slip = sp.sqrt(Va ** 2 + 8 * Tt / (rho * sp.pi * D ** 2))
        record.add("At zero ship speed (V_a = 0) in the slipstream", sp.Eq(L, lift.subs(
            {V: slip.subs(Va, 0)})), "the two steps above composed", follows="substitution",
                   subs={V: slip.subs(Va, 0)}, value=b["lift"])
        record.steps[-1].values = {Tt: b["thrust"], D: b["D"], rho: hydro.RHO, dl: b["delta"],
                                   AR: b["area"]}
        record.add(f"Lift > 0 with no ship speed: answer {ans}", None,
                   "the propeller, not the ship speed, supplies the flow", value=ans, prose=True)
    return {"answer": ans, "evidence": b}


def _answer_4c(p, record=None):
    c = disturbance_4c(p["d_4c"], p["omega_n_4c"])
    ans = "NO" if abs(c["e_final_PD"]) > 1e-6 * abs(c["d"]) else "YES"
    if record is not None:
        m = nomoto_heading_loop()
        rows = m.to_sympy()
        r, psi, Ki, Kp = sp.symbols("r psi Ki Kp")
        rd = rows["r"]
        wrap = {fl: 0 for fl in rd.atoms(sp.floor)}
        record.add("The Nomoto ship with the disturbance d at the rudder, PID law",
                   sp.Eq(sp.Symbol("r_dot"), rd),
                   "SymPy view of the composed loop; eq. (47) read as an input disturbance "
                   "(ERRATA 23)", follows="model", model=m.dot("r"))
        pd = record.add("PD: K_i = 0, and |psi - psi_d| < pi", sp.Eq(sp.Symbol("r_dot"),
                        rd.subs(wrap).subs(Ki, 0)), "ssa is the identity there",
                        follows="substitution", subs={**wrap, Ki: 0})
        record.set_values({"d": c["d"], Kp: c["Kp"]})
        eq0 = sp.Eq(0, rd.subs(wrap).subs({Ki: 0, r: 0, sp.Symbol("psi_d"): 0, sp.Symbol("d_out"): 0}))
        record.add("At rest (r = 0, psi_d = 0, no output step d_out) r_dot = 0", eq0, "equilibrium",
                   follows="substitution", subs={r: 0, "psi_d": 0, "d_out": 0}, ref=pd)
        record.add("Solve for the heading: a steady error remains", sp.Eq(psi, sp.Symbol("d") / Kp),
                   "e_ss = d / K_p", follows="solve", value=c["e_ss_closed_form"])
        d_ = sp.Symbol("d")
        record.add("Simulated (RK4, generated C): the final PD error is d/K_p, the PID error 0",
                   sp.Eq(sp.Symbol("e_final"), sp.Matrix([d_ / Kp, 0 * d_]), evaluate=False),
                   "the open-loop integrator is before the disturbance; the simulation "
                   f"(e_final_PD, e_final_PID at t = {c['t_end']:g} s) against the closed form",
                   value=[c["e_final_PD"], c["e_final_PID"]])
        record.add(f"Answer: {ans}", None, "integral action is needed", value=ans, prose=True)
    return {"answer": ans, "evidence": c}


def _answer_4d(p, record=None):
    d = added_mass_4d()
    ans = "NO" if d["max_abs_change"] > 0 else "YES"
    if record is not None:
        Hs, Ms = sp.MatrixSymbol("H", 6, 6), sp.MatrixSymbol("M_A", 6, 6)
        record.set_values({Hs: sp.Matrix(hydro.Hmtrx(d["r"])), Ms: sp.Matrix(d["M_A"])})
        record.add("The spheroid's added mass at its centre", sp.Eq(Ms, sp.Matrix(d["M_A"]),
                                                                    evaluate=False),
                   "gnc_sym.models.ship_hydro.spheroid_added_mass (the model's data, Lamb's "
                   "k-factors)", value=d["M_A"], prose=True)
        record.add("Moved to the nose: M_A' = H^T(r) M_A H(r)", sp.Eq(sp.MatrixSymbol("M_A'", 6, 6),
                   Hs.T * Ms * Hs, evaluate=False),
                   "[F21] Ch. 3 system transformation, r = r_OP", value=d["M_A_moved"])
        record.add("The change of the matrix: M_A' - M_A", sp.Eq(sp.MatrixSymbol("Delta_M_A", 6, 6),
                   Hs.T * Ms * Hs - Ms, evaluate=False), "new couplings (checked at the values)",
                   value=np.asarray(d["M_A_moved"]) - np.asarray(d["M_A"]))
        record.add(f"The matrix changes (largest change {d['max_abs_change']:.4g}): answer {ans}",
                   None, "new couplings; the kinetic energy of a motion is the same",
                   value=d["kinetic_energy"], prose=True)
    return {"answer": ans, "evidence": d}


def _answer_4e(p, record=None):
    e = munk_4e(p["U_4e"], record=record)
    ans = "YES" if e["max_real_part"] > 0 else "NO"
    if record is not None:
        lam = sp.Symbol("lambda")
        A_n = sp.Matrix(np.asarray(e["A"], dtype=float))
        chi = A_n.charpoly(lam).as_expr()   # det(lambda I - A), SymPy's Berkowitz algorithm
        record.add("The characteristic polynomial of A", sp.Eq(sp.Function("p")(lam), chi),
                   "SymPy's charpoly at the numbers, checked against CasADi's det",
                   follows="model", model=ca.det(ca.SX.sym("lambda") * ca.SX.eye(A_n.shape[0])
                                                 - ca.DM(np.asarray(e["A"], dtype=float))))
        ev = np.asarray(e["eigenvalues"])
        lams = sp.symbols(f"lambda_1:{len(ev) + 1}")
        record.set_values({lm: complex(v) for lm, v in zip(lams, ev)})
        record.add("The eigenvalues of A (" + ", ".join(f"{complex(v):.4g}" for v in ev)
                   + "): one is real and positive; each a root of p",
                   sp.Eq(sp.Symbol("p(lambda_i)"), sp.Matrix([chi.subs(lam, lm) for lm in lams]),
                         evaluate=False),
                   "the Munk moment makes det of the sway-yaw block negative ([F21] Ch. 6); "
                   "eigenvalues by numpy", value=np.zeros(len(ev)))
        record.add(f"Answer: {ans}", None, "without the Munk term all eigenvalues are stable",
                   value=e["max_real_part_no_munk"], prose=True)
    return {"answer": ans, "evidence": e}


_ANSWERS = {"4a": _answer_4a, "4b": _answer_4b, "4c": _answer_4c, "4d": _answer_4d,
            "4e": _answer_4e}


def answer(key, params=None, record=None, data=None):
    """The answer to one question (``"4a"`` … ``"4e"``), as :func:`solve` gives it.

    With ``record`` (a :class:`gnc_sym.derivation.Derivation`) the experiment writes its steps.
    Returns ``(answer, params)``.
    """
    p = _checked(params)
    return _ANSWERS[key](p, record=record), dict(p)


def solve(params=None):
    """Answer 4a–4e with the experiments above (see :data:`PARAMS` for ``--set`` names).

    Returns
    -------
    dict
        ``"4a"`` … ``"4e"``, each ``{"answer": "YES"|"NO", "evidence": {...}}``, and ``"params"``.

    Raises
    ------
    ParameterError
        Unknown name, non-number, value outside its domain, payload above 45 kg, rudder angle
        above 30 deg (stall).
    DesignError
        ``omega_n_4c`` too small for a PD design with K_d >= 0.
    """
    p = _checked(params)
    out = Result({k: f(p) for k, f in _ANSWERS.items()})
    out["params"] = dict(p)
    out.data["payload_sweep"] = _payload_sweep()   # behind the 4a figure (not serialised)
    return out


