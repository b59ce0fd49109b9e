"""Problem 2 presented: the readable answers (:func:`text`), the report section with LaTeX and figures
(:func:`report`), the plots of the altitude step and of the Monte Carlo.

The reasoning is in :mod:`gnc_sym.derivations.problem2`; this module only formats its results
(docs/PROTOCOL.md: a problem's presentation lives beside its derivation, never inside it).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import sympy as sp

from gnc_sym.io import savefig_atomic
from gnc_sym.models import uav
from gnc_sym.symbolic import sympy_str
from gnc_sym.derivations.problem2 import (LOOP, MC, _latex, monte_carlo_robustness,
                                          run_altitude_step)

__all__ = ["text", "report", "ALT_TEXT"]

#: What each figure of the report shows (its alt text).
ALT_TEXT = {
    "p2_altitude_step.png": "2d altitude step of the backstepping loop on the full model: altitude "
                            "h against its rate-limited reference and h_d, airspeed V_a, pitch and "
                            "angle of attack, elevator δ_e (deg) and throttle δ_t (%) on their own "
                            "axes",
    "p2_montecarlo.png": "2f Monte Carlo: histogram of the final altitude error h(T) − h_d with the "
                         "±1 m tolerance, and the error of each run against the controller's mass "
                         "and C_Lδe factors",
}


def text(result):
    """Readable answers of 2a-2f for the terminal."""
    r = result
    L = ["Problem 2: UAV altitude backstepping (Aerosonde, Beard & McLain 12-state model)"]
    L.append(f"  parameters: {r['params']}")
    L.append(f"2a  h_dot ≈ {sympy_str(r['2a']['h_dot'])},  theta_dot ≈ {sympy_str(r['2a']['theta_dot'])}")
    for a in r["2a"]["assumptions"]:
        L.append(f"      - {a}")
    b2 = r["2b"]
    L.append(f"2b  virtual control: -{b2['virtual_control']} = alpha1 + z2 ({b2['virtual_control_reason']})")
    L.append(f"    z1 = {sympy_str(b2['z1'])}   (printed: z1 = {b2['z1_printed']}; ERRATA 16)")
    L.append(f"    alpha1 = {sympy_str(b2['alpha1'])},  z2 = {sympy_str(b2['z2'])}")
    L.append(f"    delta_e = {sympy_str(b2['delta_e'])}")
    L.append(f"    V_dot = {sympy_str(b2['V_dot'])}  (verified: {b2['V_dot_verified']})")
    t = b2["trim"]
    L.append(f"    trim at Va = {t['Va']:g} m/s: alpha = theta = {t['alpha']:.5f} rad, "
             f"delta_e = {t['delta_e']:.5f} rad, delta_t = {t['delta_t']:.5f} (residual {t['residual']:.1e})")
    L.append(f"2c  alpha1_dot = {sympy_str(r['2c']['alpha1_dot'])}  (= hand result: {r['2c']['equals_hand_result']})")
    d = r["2d"]
    L.append(f"2d  equilibrium z = (0, 0), i.e. h = h_d, w = u*theta;  A_z = {np.round(d['A_z'], 6).tolist()}")
    L.append(f"    {d['stability']}")
    L.append(f"    P = {np.round(d['P'], 6).tolist()}, decay rate {d['decay_rate']:.6g} 1/s")
    L.append("    not covered by the proof:")
    for s in d["not_covered"]:
        L.append(f"      - {s}")
    L.append(f"2e  signals: {', '.join(r['2e']['signals'])}")
    for s, sen in r["2e"]["sensors"].items():
        L.append(f"      {s}: {sen}")
    f2 = r["2f"]
    L.append(f"2f  robust: {f2['robust']}. {f2['reason']}")
    L.append(f"    {f2['runs']} runs, T = {f2['T']:g} s: h error mean {f2['h_error_mean']:.3g} m, "
             f"std {f2['h_error_std']:.3g} m, p95 |e| {f2['h_error_abs_p95']:.3g} m, "
             f"max |e| {f2['h_error_abs_max']:.3g} m, within 1 m {f2['fraction_within_1m']:.1%} "
             f"({f2['backend']}, {f2['parallel']}, {f2['wall_time_s']:.2f} s)")
    return "\n".join(L)


def _plot_step(sim, path):
    """The altitude step (matplotlib's object API: no pyplot, no GUI backend)."""
    from matplotlib.figure import Figure

    res, U, p = sim["result"], sim["u"], sim["params"]
    fig = Figure(figsize=(7, 9.5))
    ax = fig.subplots(5, 1, sharex=True)
    ax[0].plot(res.t, res["h"], label="$h$")
    ax[0].plot(res.t, res["h_ref"], "--", label="$h_{ref}$ (rate-limited)")
    ax[0].axhline(p["h_d"], color="k", lw=0.5, label=f"$h_d$ = {p['h_d']:g} m")
    ax[0].set_ylabel("altitude (m)")
    ax[0].legend(fontsize=8)
    ax[1].plot(res.t, sim["Va"], label="$V_a$")
    ax[1].set_ylabel("$V_a$ (m/s)")
    ax[2].plot(res.t, np.degrees(res["theta"]), label=r"pitch $\theta$")
    ax[2].plot(res.t, np.degrees(np.arctan2(res["w"], res["u"])), label=r"angle of attack $\alpha$")
    ax[2].set_ylabel("angle (deg)")
    ax[2].legend(fontsize=8)
    # elevator (deg) and throttle (%) have different units and ranges: one axis each
    ax[3].plot(res.t, np.degrees(U[:, 0]), label=r"elevator $\delta_e$")
    ax[3].set_ylabel(r"$\delta_e$ (deg)")
    ax[4].plot(res.t, 100 * U[:, 3], color="C1", label=r"throttle $\delta_t$")
    ax[4].set_ylabel(r"$\delta_t$ (%)")
    ax[4].set_xlabel("t (s)")
    fig.suptitle(f"Backstepping altitude step, Va = {p['Va']:g} m/s, k1 = {p['k1']:g}, k2 = {p['k2']:g}")
    # fixed margins: tight_layout would draw the figure twice
    fig.subplots_adjust(left=0.11, right=0.975, bottom=0.06, top=0.95, hspace=0.14)
    savefig_atomic(fig, path, force=True, dpi=110)


def _plot_mc(mc, path):
    """Histogram and scatter of the 2f runs (object API, no pyplot)."""
    from matplotlib.figure import Figure

    e = mc["errors"]
    fig = Figure(figsize=(9, 3.5))
    ax = fig.subplots(1, 2)
    ax[0].hist(e[np.isfinite(e)], bins=40, label="runs per bin")
    tol = MC["tolerance"]
    for x in (-tol, tol):
        ax[0].axvline(x, color="k", lw=0.6, label=f"±{tol:g} m tolerance")
    by_label = dict(zip(*ax[0].get_legend_handles_labels()[::-1]))   # the two lines: one entry
    ax[0].legend(by_label.values(), by_label.keys(), fontsize=7)
    ax[0].set_xlabel(f"h(T) - h_d (m), T = {mc['T']:g} s")
    ax[0].set_ylabel("runs")
    fac = mc["factors"]
    i = list(MC["perturbed"]).index("C_Ldelta_e") if "C_Ldelta_e" in MC["perturbed"] else 0
    j = list(MC["perturbed"]).index("m") if "m" in MC["perturbed"] else 0
    sc = ax[1].scatter(fac[:, j], fac[:, i], c=np.clip(np.abs(e), 0, 10), s=6)
    ax[1].set_xlabel(f"controller {MC['perturbed'][j]} / true")
    ax[1].set_ylabel(f"controller {MC['perturbed'][i]} / true")
    # fixed margins: tight_layout would draw the figure twice
    fig.subplots_adjust(left=0.075, right=0.96, bottom=0.17, top=0.86, wspace=0.22)
    fig.colorbar(sc, ax=ax[1], label="|h - h_d| (m)")
    fig.suptitle(f"2f Monte Carlo: {mc['runs']} runs, controller model ±{MC['spread']:.0%}")
    savefig_atomic(fig, path, force=True, dpi=110)


def report(result, fig_dir):
    """Markdown section for Problem 2 (LaTeX, figures written into ``fig_dir``)."""
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    r = result
    p = r["params"]
    data = getattr(r, "data", {})
    # answers without their arrays (e.g. read back from JSON): simulate again
    sim = data.get("step") or run_altitude_step(p)
    _plot_step(sim, fig_dir / "p2_altitude_step.png")
    mc = data.get("mc") or monte_carlo_robustness(p)
    _plot_mc(mc, fig_dir / "p2_montecarlo.png")
    lx = _latex
    b2, d = r["2b"], r["2d"]
    t = b2["trim"]
    s = sim["summary"]
    out = [
        f"Backstepping altitude control. Model: Beard & McLain 12-state fixed-wing model with the Aerosonde figures "
        f"({uav.AEROSONDE_SOURCE}), corrected per ERRATA 12–14. Parameters: "
        + ", ".join(f"${k} = {v:g}$" for k, v in p.items()) + ".",
        "",
        "### 2a",
        f"$$\\dot h \\approx {lx(r['2a']['h_dot'])}, \\qquad \\dot\\theta \\approx {lx(r['2a']['theta_dot'])}$$",
        f"To first order $\\dot h = {lx(r['2a']['first_order']['h_dot'])}$ and "
        f"$\\dot\\theta = {lx(r['2a']['first_order']['theta_dot'])}$ (ERRATA 15): assumptions",
        "",
        *[f"- {a}" for a in r["2a"]["assumptions"]],
        "",
        "### 2b",
        f"Virtual control: $-{b2['virtual_control']} = \\alpha_1 + z_2$. {b2['virtual_control_reason']}.",
        "",
        f"$$z_1 = {lx(b2['z1'])}\\quad(\\text{{printed: }} z_1 = h\\text{{, which regulates }} h \\to 0;"
        f"\\ \\text{{ERRATA 16}})$$",
        f"$$\\alpha_1 = {lx(b2['alpha1'])}, \\qquad z_2 = {lx(b2['z2'])}$$",
        f"$$\\delta_e = {lx(b2['delta_e'])}, \\qquad \\dot V = {lx(b2['V_dot'])}\\ "
        f"(\\text{{verified: {b2['V_dot_verified']}}})$$",
        f"with $f$ and $b$ from the model's $\\dot w = f + b\\,\\delta_e$:",
        f"$$b = {lx(b2['b'])}$$",
        f"$$f = {lx(b2['f'])}$$",
        f"Trim at $V_a = {t['Va']:g}$ m/s: $\\alpha = \\theta = {t['alpha']:.5f}$ rad, "
        f"$\\delta_e = {t['delta_e']:.5f}$ rad, $\\delta_t = {t['delta_t']:.5f}$ "
        f"(residual {t['residual']:.1e}).",
        "",
        "### 2c",
        f"$$\\dot\\alpha_1 = {lx(r['2c']['alpha1_dot'])}$$ (computed as $\\partial\\alpha_1/\\partial x\\,\\dot x$ "
        f"with `casadi.jtimes`; equal to the exam's eq. (22): {r['2c']['equals_hand_result']}).",
        "",
        "### 2d",
        f"Equilibrium $z = 0$, i.e. $h = h_d$, $w = u\\theta$. "
        f"$$\\dot z = (-K + S)z = {lx(sp.Matrix(d['A_z_symbolic']))} z,\\qquad A_z = "
        f"{lx(sp.Matrix(np.round(d['A_z'], 6)))}$$",
        d["stability"],
        "",
        f"LMI certificate (cvxpy + Clarabel): $P = {lx(sp.Matrix(np.round(d['P'], 5)))}$, "
        f"decay rate {d['decay_rate']:.5g} 1/s.",
        "",
        "Not covered by the proof:",
        "",
        *[f"- {x}" for x in d["not_covered"]],
        "",
        "### 2e",
        "Signals read by the law (free symbols of $\\delta_e$ written with the model's $f$, $b$): "
        + ", ".join(f"`{x}`" for x in r["2e"]["signals"]) + ".",
        "",
        *[f"- `{k}`: {v}" for k, v in r["2e"]["sensors"].items()],
        "",
        "### Closed loop on the full model",
        f"Altitude step {LOOP['h0']:g} m → {p['h_d']:g} m (reference rate-limited to "
        f"{LOOP['hdot_max']:g} m/s), throttle PI on $V_a$, wings held level; RK4, "
        f"$h = {LOOP['dt']:g}$ s, generated C. Final $h - h_d$ = {s['h_error_final']:.2e} m, "
        f"$V_a$ error {s['Va_error_final']:.2e} m/s, settled within 1 m after "
        f"{s['settling_time_1m']:.1f} s, largest $|\\delta_e|$ = {s['delta_e_max_abs']:.3f} rad.",
        "",
        f"![{ALT_TEXT['p2_altitude_step.png']}](figures/p2_altitude_step.png)",
        "",
        "### 2f",
        f"robust = **{r['2f']['robust']}**. {r['2f']['reason']}",
        "",
        f"| runs | T (s) | mean e (m) | std e (m) | p95 abs e (m) | max abs e (m) | within 1 m | diverged |",
        "|---|---|---|---|---|---|---|---|",
        f"| {r['2f']['runs']} | {r['2f']['T']:g} | {r['2f']['h_error_mean']:.3g} | "
        f"{r['2f']['h_error_std']:.3g} | {r['2f']['h_error_abs_p95']:.3g} | "
        f"{r['2f']['h_error_abs_max']:.3g} | {r['2f']['fraction_within_1m']:.1%} | {r['2f']['diverged']} |",
        "",
    ]
    out += [f"![{ALT_TEXT['p2_montecarlo.png']}](figures/p2_montecarlo.png)", ""]
    from gnc_sym.derivations.explain import with_steps

    return with_steps("\n".join(out), result, "2")
