"""Problem 4 presented: the readable answers (:func:`text`) and the report section with the figures of
the five concept checks (:func:`report`).

The reasoning is in :mod:`gnc_sym.derivations.problem4`; this module only formats its results
(docs/PROTOCOL.md: a problem's presentation lives beside its derivation, never inside it).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from gnc_sym.io import savefig_atomic
from gnc_sym.derivations.fmt import bmatrix as _bm, num, vec
from gnc_sym.derivations.problem4 import (  # noqa: F401 - the derivation this presents
    _payload_sweep,
    A44_MODEL,
    SEA_STATES,
)

__all__ = ["text", "report"]


def _g(v, digits=4):
    """A number with 4 significant digits (:func:`gnc_sym.derivations.fmt.num`)."""
    return num(v, digits)


def _gl(vs, digits=4):
    """A vector with 4 significant digits (:func:`gnc_sym.derivations.fmt.vec`)."""
    return vec(vs, digits)


def text(result):
    """Readable answers for the terminal, one block per sub-question."""
    a, b, c, d, e = (result[k]["evidence"] for k in ("4a", "4b", "4c", "4d", "4e"))
    L, Ld = a["light"], a["loaded"]
    sl, sd = a["sea_state"]["light"], a["sea_state"]["loaded"]
    lines = ["Problem 4 — concept checks", ""]
    lines += [f"4a  {result['4a']['answer']}: Otter USV, T = 2 pi sqrt((I + A)/(rho g nabla GM))",
              f"      light  (m = {L['mass']:.0f} kg): GM_T = {_g(L['GM_T'])} m, GM_L = "
              f"{_g(L['GM_L'])} m, T_roll = {_g(L['T_roll'])} s, T_pitch = {_g(L['T_pitch'])} s",
              f"      loaded (m = {Ld['mass']:.0f} kg): GM_T = {_g(Ld['GM_T'])} m, GM_L = "
              f"{_g(Ld['GM_L'])} m, T_roll = {_g(Ld['T_roll'])} s, T_pitch = {_g(Ld['T_pitch'])} s",
              "      sea state is not in the formula (ERRATA 24); with A44(omega) the roll period "
              "taken at the wave peak frequency is"]
    for s in SEA_STATES:
        lines.append(f"        {s}: {_g(sl['at_sea_state_peak'][s]['T_roll'])} s (light), "
                     f"{_g(sd['at_sea_state_peak'][s]['T_roll'])} s (loaded)")
    lines.append(f"        resonance omega^2 (I + A44(omega)) = C44: {_g(sl['T_roll_resonance'])} s "
                 f"(light), {_g(sd['T_roll_resonance'])} s (loaded)")
    lines += [f"4b  {result['4b']['answer']}: at V_a = 0 the slipstream gives V_s = sqrt(8T/(rho pi "
              f"D^2)) = {_g(b['V_slip'])} m/s; lift = {_g(b['lift'] / 1e3)} kN at delta = "
              f"{_g(math.degrees(b['delta']))} deg (0 N without the propeller)"]
    lines += [f"4c  {result['4c']['answer']}: psi = K/(s(Ts+1)) (delta + d) (ERRATA 23), d = "
              f"{_g(c['d'])} rad, Kp = {_g(c['Kp'])}, Kd = {_g(c['Kd'])}, Ki = {_g(c['Ki'])}",
              f"      PD : e(t_end) = {_g(c['e_final_PD'], 8)} rad, closed form d/Kp = "
              f"{_g(c['e_ss_closed_form'], 8)} rad",
              f"      PID: e(t_end) = {_g(c['e_final_PID'], 3)} rad",
              f"      other reading (output step d_out): PD gives y - psi_d = "
              f"{_g(c['output_reading']['y_final_PD'], 3)} rad (rejected; the answer would flip)"]
    lines += [f"4d  {result['4d']['answer']}: spheroid M_A moved from the centre to the nose "
              f"(r = {_gl(d['r'])} m): {len(d['changed'])} entries change, max |change| = "
              f"{_g(d['max_abs_change'])}; kinetic energy {_g(d['kinetic_energy']['at_centre'], 8)}"
              f" J = {_g(d['kinetic_energy']['at_nose'], 8)} J"]
    lines += [f"4e  {result['4e']['answer']}: finless torpedo hull at U = {_g(e['U'])} m/s, Munk "
              f"(X_udot - Y_vdot) U = {_g(e['munk_coefficient'])} kg m/s",
              f"      eigenvalues with Munk {_gl(e['eigenvalues'])}, without "
              f"{_gl(e['eigenvalues_no_munk'])}"]
    return "\n".join(lines)


def _figures(result, fig_dir):
    """The 4a and 4c figures (matplotlib's object API: no pyplot, no GUI backend)."""
    from matplotlib.figure import Figure

    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    c = result["4c"]["evidence"]
    tr = c["trajectories"]
    fig = Figure(figsize=(7, 3.6))
    ax = fig.subplots()
    ax.plot(tr["t"], np.degrees(tr["psi_PD"]), label="PD, input disturbance d")
    ax.plot(tr["t"], np.degrees(tr["psi_PID"]), label="PID, input disturbance d")
    ax.plot(tr["t"], np.degrees(tr["y_PD_output_dist"]), "--", label="PD, output step (y)")
    ax.axhline(math.degrees(c["e_ss_closed_form"]), color="k", lw=0.8, ls=":",
               label="d/K_p (closed form)")
    ax.set_xlim(0, min(600.0, float(tr["t"][-1])))
    ax.set_xlabel(f"t (s)  [simulated to {c['t_end']:g} s]")
    ax.set_ylabel("heading error (deg)")
    ax.set_title("4c: Nomoto heading loop, constant disturbance")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    # fixed margins: tight_layout would draw the figure twice
    fig.subplots_adjust(left=0.11, right=0.96, bottom=0.165, top=0.9)
    savefig_atomic(fig, fig_dir / "p4_nomoto_disturbance.png", force=True, dpi=120)

    sw = getattr(result, "data", {}).get("payload_sweep") or _payload_sweep()
    fig = Figure(figsize=(7, 3.4))
    ax = fig.subplots()
    ax.plot(sw["payload"], sw["T_roll"], label="roll")
    ax.plot(sw["payload"], sw["T_pitch"], label="pitch")
    ax.set_xlabel("payload m_p (kg)")
    ax.set_ylabel("natural period (s)")
    ax.set_title("4a: Otter USV natural periods vs load condition")
    ax.legend()
    ax.grid(True, alpha=0.3)
    # fixed margins: tight_layout would draw the figure twice
    fig.subplots_adjust(left=0.11, right=0.975, bottom=0.175, top=0.89)
    savefig_atomic(fig, fig_dir / "p4_periods.png", force=True, dpi=120)
    return ["p4_periods.png", "p4_nomoto_disturbance.png"]


def report(result, fig_dir):
    """Markdown section for Problem 4 (LaTeX in $...$), figures written into ``fig_dir``."""
    _figures(result, fig_dir)
    a, b, c, d, e = (result[k]["evidence"] for k in ("4a", "4b", "4c", "4d", "4e"))
    L, Ld = a["light"], a["loaded"]
    R = []
    R += ["Each answer is backed by an experiment on the toolkit's models "
          "(`gnc_sym.models.ship_hydro`, `gnc_sym.models.ship`). The printed answers are all "
          "confirmed; ERRATA 23 and 24 concern the wording.", ""]
    # 4a
    R += [f"### 4a — roll and pitch periods depend on load (and sea state?): **{result['4a']['answer']}**",
          "",
          "$$T = 2\\pi\\sqrt{\\frac{I + A}{\\rho g \\nabla \\overline{GM}}}$$ "
          "(Fossen 2021, Ch. 4), for the Otter USV with the hydrostatics of MSS `otter.m` "
          "(keel fixed at the light draught, inertia about the combined CG, "
          "$A_{44} = 0.2 I_x$, $A_{55} = 0.8 I_y$):", "",
          "| condition | mass (kg) | ∇ (m³) | draught (m) | GM_T (m) | GM_L (m) | T_roll (s) | T_pitch (s) |",
          "|---|---|---|---|---|---|---|---|"]
    for name, k in (("light", L), (f"loaded ({Ld['mp']:g} kg payload)", Ld)):
        R.append(f"| {name} | {k['mass']:.0f} | {_g(k['nabla'])} | {_g(k['draft'])} | "
                 f"{_g(k['GM_T'])} | {_g(k['GM_L'])} | {_g(k['T_roll'])} | {_g(k['T_pitch'])} |")
    ep = a["eigen_periods"]
    R += ["", f"The engine's linearisation of the free roll/pitch model gives the same periods from "
          f"its eigenvalues $\\pm i\\omega$: {_g(ep['light']['T_roll'])} / "
          f"{_g(ep['light']['T_pitch'])} s (light), {_g(ep['loaded']['T_roll'])} / "
          f"{_g(ep['loaded']['T_pitch'])} s (loaded).", "",
          "![4a natural periods in roll and pitch of the Otter USV against the payload mass]"
          "(figures/p4_periods.png)", "",
          "**Sea state (ERRATA 24).** The sea state does not appear in the formula. It enters only "
          "indirectly: the added inertia is frequency dependent, "
          "$A_{44}(\\omega) = A_\\infty + b(\\omega_r^2-\\omega^2)/D(\\omega)$ "
          "(a passive second-order fluid-memory kernel, illustrative coefficients "
          f"$A_0 = {A44_MODEL['A0_frac']} I_x$, $\\omega_r = {A44_MODEL['omega_r']}$ rad/s, "
          f"$\\zeta_r = {A44_MODEL['zeta_r']}$), and nonlinear damping depends on the amplitude. "
          "Taking $A_{44}$ at the peak frequency of two sea states:", "",
          "| | light T_roll (s) | loaded T_roll (s) |", "|---|---|---|",
          f"| constant $A_{{44}} = A_\\infty$ | {_g(L['T_roll'])} | {_g(Ld['T_roll'])} |"]
    for s in SEA_STATES:
        R.append(f"| $A_{{44}}(\\omega_p)$, {s} | "
                 f"{_g(a['sea_state']['light']['at_sea_state_peak'][s]['T_roll'])} | "
                 f"{_g(a['sea_state']['loaded']['at_sea_state_peak'][s]['T_roll'])} |")
    R += [f"| resonance $\\omega^2(I + A_{{44}}(\\omega)) = C_{{44}}$ | "
          f"{_g(a['sea_state']['light']['T_roll_resonance'])} | "
          f"{_g(a['sea_state']['loaded']['T_roll_resonance'])} |", "",
          "So YES: load changes the periods directly; the sea-state dependence is indirect "
          "(the weakest of the five items, as ERRATA 24 notes).", ""]
    # 4b
    R += [f"### 4b — rudders at zero speed in DP: **{result['4b']['answer']}**", "",
          "Actuator-disc momentum theory gives the slipstream speed behind a propeller of thrust "
          "$T$ and diameter $D$:",
          "$$V_s = \\sqrt{V_a^2 + \\frac{8T}{\\rho\\pi D^2}},\\qquad "
          "L = \\tfrac12 \\rho A_R C_{L\\alpha}\\,\\delta\\, V_s^2 .$$",
          f"At $V_a = 0$, $T = {_g(b['thrust'] / 1e3)}$ kN, $D = {_g(b['D'])}$ m: "
          f"$V_s = {_g(b['V_slip'])}$ m/s; with $A_R = {_g(b['area'])}$ m², "
          f"$\\Lambda = {_g(b['aspect_ratio'])}$ ($C_{{L\\alpha}} = {_g(b['C_L_alpha'])}$/rad, "
          f"Whicker–Fehlner) and $\\delta = {_g(math.degrees(b['delta']))}°$ the lift is "
          f"**{_g(b['lift'] / 1e3)} kN** (0 N without the propeller). Lift is zero only at zero "
          "*water* speed at the rudder; the propeller supplies that speed.", ""]
    # 4c
    R += [f"### 4c — the Nomoto integrator removes a constant disturbance: **{result['4c']['answer']}**",
          "",
          "**ERRATA 23.** The printed eq. (47), $h(s) = \\frac{K}{s(Ts+1)} + d(s)$, adds a signal "
          "to a transfer function. The intended model is a wind-*moment* (input) disturbance:",
          "$$\\psi(s) = \\frac{K}{s(Ts+1)}\\big(\\delta(s) + d(s)\\big).$$",
          f"Nomoto $T = {_g(c['T'])}$ s, $K = {_g(c['K'])}$ 1/s, $d = {_g(c['d'])}$ rad; gains by "
          f"pole placement ($\\omega_n = {_g(c['omega_n'])}$ rad/s, $\\zeta = 1$): "
          f"$K_p = {_g(c['Kp'])}$, $K_d = {_g(c['Kd'])}$ s, $K_i = \\omega_n K_p/10 = {_g(c['Ki'])}$ 1/s. "
          f"Simulated with RK4 ($h = {c['h']}$ s, {c['steps']} steps, one `mapaccum`, "
          f"backend `{c['backend']}`):", "",
          "| law | simulated $e(t_{end})$ (rad) | closed form (rad) |", "|---|---|---|",
          f"| PD | {_g(c['e_final_PD'], 8)} | $d/K_p$ = {_g(c['e_ss_closed_form'], 8)} |",
          f"| PID | {_g(c['e_final_PID'], 3)} | 0 |", "",
          "The open-loop integrator sits *after* the disturbance, so it cannot cancel it: at "
          "equilibrium $K(\\delta + d) = 0$ needs $\\delta = -d$, which PD can only produce with "
          "$e = d/K_p$. **NO**, integral action is needed.", "",
          f"*Other reading* (an additive output step $y = \\psi + d$): PD drives "
          f"$y - \\psi_d$ to {_g(c['output_reading']['y_final_PD'], 3)} rad — the type-1 loop "
          "rejects it and the answer would flip to YES; that reading is not the intended one.", "",
          "![4c heading error of the Nomoto loop under a constant disturbance: PD and PID with an "
          "input disturbance, PD with an output step, and the closed-form offset d/K_p]"
          "(figures/p4_nomoto_disturbance.png)", ""]
    # 4d
    R += [f"### 4d — added mass independent of the origin: **{result['4d']['answer']}**", "",
          "Moving the origin by $r$ (from the new origin to the old one): "
          "$M_A' = H^\\top(r) M_A H(r)$, $H(r) = \\begin{bmatrix} I_3 & S^\\top(r) \\\\ 0 & I_3 "
          "\\end{bmatrix}$ (Fossen 2021, Ch. 3; MSS `Hmtrx`). For the prolate spheroid "
          f"($a = {d['a']}$ m, $b = {d['b']}$ m, Lamb's k-factors) at its centre and at the nose, "
          f"$r = {_bm(d['r'][:, None].T)}^\\top$ m:",
          f"$$M_A = {_bm(d['M_A'])},$$", f"$$M_A' = {_bm(d['M_A_moved'])}.$$",
          f"{len(d['changed'])} entries change (max |change| {_g(d['max_abs_change'])}); the "
          f"kinetic energy of one motion is the same in both descriptions "
          f"({_g(d['kinetic_energy']['at_centre'], 8)} J = {_g(d['kinetic_energy']['at_nose'], 8)} J)."
          " The *matrix* depends on the origin; the physics does not.", ""]
    # 4e
    R += [f"### 4e — Coriolis forces can destabilise: **{result['4e']['answer']}**", "",
          "Surge-sway-yaw model of a finless torpedo hull (prolate spheroid, Lamb's k-factors, "
          "linear damping), with rigid-body and added-mass Coriolis terms; in yaw the rigid-body "
          "parts cancel and the **Munk moment** remains:",
          "$$(I_z - N_{\\dot r})\\dot r = -(X_{\\dot u} - Y_{\\dot v})\\,u v + N_r r + \\tau_N .$$",
          f"Linearised by the engine (exact Jacobians) at $u = U = {_g(e['U'])}$ m/s, "
          f"$(X_{{\\dot u}} - Y_{{\\dot v}})U = {_g(e['munk_coefficient'])}$ kg m/s:",
          f"$$A = {_bm(e['A'])},\\quad \\lambda = {_gl(e['eigenvalues'])}.$$",
          f"Without the Munk moment: $\\lambda = {_gl(e['eigenvalues_no_munk'])}$. The positive "
          f"eigenvalue {_g(e['max_real_part'])} 1/s is caused by the Coriolis (Munk) term: "
          "**YES**.", ""]
    from gnc_sym.derivations.explain import with_steps

    return with_steps("\n".join(R), result, "4")
