"""Problem 3 presented: the readable answers (:func:`text`), the 3f figures (:func:`figures`) and the
report section (:func:`report`).

The reasoning is in :mod:`gnc_sym.derivations.problem3`; this module only formats its results
(docs/PROTOCOL.md: a problem's presentation lives beside its derivation, never inside it).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from gnc_sym.io import savefig_atomic
from gnc_sym.derivations.fmt import bmatrix as _bm, matrix_text as _m
from gnc_sym.models import navigation as nav
from gnc_sym.derivations.problem3 import (  # noqa: F401 - the derivation this presents
    BIAS_TRUE,
    OUTAGE,
    resolve,
    run_estimators,
)

__all__ = ["text", "report", "figures", "ALT_TEXT"]

#: What each figure of :func:`figures` shows (its alt text in the report).
ALT_TEXT = {
    "p3_errors.png": "3f position errors (N, E, D; m) and velocity errors (m/s) of the INS "
                     "observer and the LTV Kalman filter, with the KF's ±3σ band and the GNSS "
                     "outage shaded",
    "p3_bias_nees.png": "3f accelerometer-bias estimates of the KF with their ±3σ bands against "
                        "the true biases, and the Monte-Carlo NEES of the KF between its 95 % "
                        "bounds, the GNSS outage shaded",
}


def text(result):
    """Readable answers for the terminal."""
    r = result
    L = ["Problem 3 - estimation and navigation", ""]
    a = r["3a"]["sensors"]
    L += [f"3a  underwater vehicles: {', '.join(a['underwater_vehicles'])}; surface ships: "
          f"{', '.join(a['surface_ships'])} (z1 position, z2 specific force; ERRATA 22)"]
    L += [f"3b  z2 = {r['3b']['z2']}; derived with jtimes, max error at random points "
          f"{r['3b']['max_identity_error']:.3g} m/s^2 (ERRATA 18)"]
    for key in ("3c", "3d"):
        c = r[key]
        L += [f"{key}  x = {c['x']}, u = {c['u']}", "  A(t) =", _m(c["A_t"]), "  B =", _m(c["B"]),
              "  C(t) =", _m(c["C_t"]), "  D(t) =", _m(c["D_t"]), "  E =", _m(c["E"])]
    L += [f"    observable over the manoeuvre (LTV Gramian): {r['3d']['observable']} "
          f"(scaled min eig {r['3d']['gramian_scaled_min_eig']:.3g})"]
    e = r["3e"]
    L += [f"3e  K1 = {np.diag(e['K1']).tolist()} I, K2 = {np.diag(e['K2']).tolist()} I, "
          f"error poles {np.round(e['error_poles'], 4).tolist()}",
          f"    A_e depends on R: {e['error_dynamics_depend_on_R']}; LMI decay rate "
          f"{e['decay_rate']:.4g} 1/s; P =", _m(e["P"], 3)]
    f = r["3f"]
    L += [f"3f  RMSE position KF {f['rmse_position']['kf']['all']:.3g} m, INS "
          f"{f['rmse_position']['ins']['all']:.3g} m; outage max error KF "
          f"{f['max_position_error_outage']['kf']:.3g} m, INS "
          f"{f['max_position_error_outage']['ins']:.3g} m",
          f"    NEES avg {f['nees']['average']:.3g} in [{f['nees']['bounds_95'][0]:.3g}, "
          f"{f['nees']['bounds_95'][1]:.3g}], bias error {np.abs(f['bias_error']['final']).max():.2g}"
          f" m/s^2, ns/step KF {f['ns_per_step']['kf']:.0f}, INS {f['ns_per_step']['ins']:.0f}"]
    for k, v in f["comparison"].items():
        L += [f"    {k}:"] + [f"      - {s}" for s in v]
    return "\n".join(L)


def figures(run, fig_dir, outage=OUTAGE):
    """The 3f figures from the arrays of :func:`run_estimators` (matplotlib's object API: no
    pyplot, so no GUI backend is touched or imported)."""
    from matplotlib.figure import Figure

    fig_dir = Path(fig_dir)
    # at most ~6000 points per curve (every 5th IMU sample of 3f: 0.05 s, several per pixel)
    k = max(1, len(run["t"]) // 6000)
    t, s = run["t"][::k], run["kf_sigma"][::k]
    e = {name: v[::k] for name, v in run["errors"].items()}
    kf_x, nees_mc = run["kf_x"][::k], run["nees_mc"][::k]
    files = []
    fig = Figure(figsize=(10, 7))
    axs = fig.subplots(3, 2, sharex=True)
    for i, ax in enumerate(axs[:, 0]):
        ax.plot(t, e["ins_p"][:, i], lw=0.8, label="INS observer")
        ax.plot(t, e["kf_p"][:, i], lw=0.8, label="LTV KF")
        ax.fill_between(t, -3 * s[:, i], 3 * s[:, i], color="0.8", label="KF ±3σ")
        ax.axvspan(*outage, color="orange", alpha=0.15, label="GNSS outage")
        ax.set_ylabel(f"{nav.POSITION[i]} error (m)")
        ax.set_ylim(-10, 10)
    for i, ax in enumerate(axs[:, 1]):
        ax.plot(t, e["ins_v"][:, i], lw=0.8, label="INS observer")
        ax.plot(t, e["kf_v"][:, i], lw=0.8, label="LTV KF (NED)")
        ax.axvspan(*outage, color="orange", alpha=0.15, label="GNSS outage")
        ax.set_ylabel(f"{nav.VELOCITY_N[i]} error (m/s)")
        ax.set_ylim(-1, 1)
    axs[0, 0].legend(fontsize=7)
    axs[0, 1].legend(fontsize=7)
    for ax in axs[-1]:
        ax.set_xlabel("t (s)")
    # fixed margins: tight_layout would draw the figure twice
    fig.subplots_adjust(left=0.08, right=0.985, bottom=0.085, top=0.97, wspace=0.2, hspace=0.16)
    savefig_atomic(fig, fig_dir / "p3_errors.png", force=True, dpi=100)
    files.append("p3_errors.png")
    fig = Figure(figsize=(8, 5))
    axs = fig.subplots(2, 1, sharex=True)
    for i in range(3):
        xyz = "xyz"[i]
        line, = axs[0].plot(t, kf_x[:, 6 + i], label=f"KF estimate $\\hat b_{xyz}$")
        axs[0].fill_between(t, kf_x[:, 6 + i] - 3 * s[:, 6 + i],
                            kf_x[:, 6 + i] + 3 * s[:, 6 + i], alpha=0.2, color=line.get_color(),
                            label=f"$\\hat b_{xyz} \\pm 3\\sigma$")
        axs[0].axhline(BIAS_TRUE[i], ls="--", color=line.get_color(), lw=0.7,
                       label=f"true $b_{xyz}$ = {BIAS_TRUE[i]:g}")
    axs[0].axvspan(*outage, color="orange", alpha=0.15, label="GNSS outage")
    axs[0].set_ylabel("bias (m/s²)")
    axs[0].legend(fontsize=7, ncol=4)
    axs[1].plot(t, nees_mc, lw=0.6, label=f"KF NEES, average of {run['nees']['runs']} runs")
    nb = run["nees"]["bounds_95"]
    for b, which in zip(nb, ("lower", "upper")):
        axs[1].axhline(b, color="r", ls="--", lw=0.8,
                       label=f"95 % {which} bound of the {run['nees']['runs']}-run average: "
                             f"{b:.3g}")
    axs[1].axvspan(*outage, color="orange", alpha=0.15, label="GNSS outage")
    axs[1].legend(fontsize=7, ncol=2, loc="upper right")
    axs[1].set_ylabel(f"NEES ({run['nees']['runs']} runs)")
    axs[1].set_xlabel("t (s)")
    axs[1].set_ylim(0, 3 * nb[1])
    # fixed margins: tight_layout would draw the figure twice
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.12, top=0.97, hspace=0.1)
    savefig_atomic(fig, fig_dir / "p3_bias_nees.png", force=True, dpi=100)
    files.append("p3_bias_nees.png")
    return files


def report(result, fig_dir):
    """Markdown section for Problem 3 (LaTeX in $…$); figures written into ``fig_dir``."""
    r = result
    run = getattr(r, "data", {}).get("run")
    if run is None:   # answers without their arrays (e.g. read back from JSON): run 3f again
        P, M, D = resolve(r["params"])
        run = run_estimators(P, M, D)
    files = figures(run, fig_dir)
    a = r["3a"]
    c, d, e, f = r["3c"], r["3d"], r["3e"], r["3f"]
    L = ["### 3a Sensors", "",
         f"- $z_1$ (position): underwater vehicles: {', '.join(a['z1_position']['underwater_vehicles'])}; "
         f"surface ships: {', '.join(a['z1_position']['surface_ships'])}.",
         "- $z_2$ (specific force): an IMU's accelerometers on both.",
         "- ERRATA 22: the printed text calls them acceleration and position in swapped order.", "",
         "### 3b Specific force in BODY", "",
         "With $v^n = R(\\Theta)v^b$ and $\\dot\\Theta = T(\\Theta)\\omega$, the engine differentiates "
         "$R(\\Theta)v^b$ in forward mode (`jtimes`) and forms $z_2 = R^\\top(\\dot v^n - g^n) + w_2$. "
         "Simplified, this is eq. (32):",
         "$$z_2 = \\dot v^b + S(t)v^b - R(t)^\\top g^n + w_2 .$$",
         f"The two agree at 200 random attitudes, rates and velocities to "
         f"{r['3b']['max_identity_error']:.2g} m/s². ERRATA 18: the first line of (34) should read "
         "$R_n^b(R_b^n(\\dot v^b + \\omega\\times v^b) - g^n)$.", "",
         "### 3c LTV model (Jacobians of the vehicle model)", "",
         f"$x = [{', '.join(c['x'])}]^\\top$, $u = [{', '.join(c['u']).replace('_', '_')}]^\\top$ "
         "(gravity is part of u), REMUS 100 [P01]:",
         f"$$M = {_bm(c['M'])},\\quad D = {_bm(c['D'])}$$",
         f"$$A(t) = {_bm(c['A_t'], 3)}$$", f"$$B = {_bm(c['B'], 3)},\\quad E = {_bm(c['E'], 3)}$$",
         f"$$C(t) = {_bm(c['C_t'], 3)},\\quad D(t) = {_bm(c['D_t'], 3)}$$",
         "These have the exam's forms $A = [[0, R],[0, -M^{-1}D]]$, $C = [[I, 0],[0, S - M^{-1}D]]$, "
         "$D = [[0, 0],[M^{-1}, -R^\\top]]$ and $E = [0; I_3]$ (ERRATA 19). ERRATA 20: "
         "$\\partial z_2/\\partial v_1 = I$, so $w_2$ and $v_1$ are correlated; the filter adds "
         "$q_v/h$ to the accelerometer variance and neglects the cross-covariance.", "",
         "### 3d Bias-augmented model", "",
         f"$$A_a(t) = {_bm(d['A_t'], 3)},\\quad C_a(t) = {_bm(d['C_t'], 3)}$$",
         f"Observable along the manoeuvre: **{d['observable']}** (LTV Gramian on "
         f"{d['gramian_interval']} s, Jacobi-scaled smallest eigenvalue "
         f"{d['gramian_scaled_min_eig']:.3g}; frozen-time rank {d['frozen_rank']} of 9). "
         "ERRATA 21: 'under 3c)'; $B_a$ and $E_a$ are constant.", "",
         "### 3e INS observer", "",
         "Solving (31) for $\\dot v^n$ gives (44), $u_a^n = R z_2 + g^n - R w_2$ (engine vs formula: "
         f"{e['ua_identity_error']:.2g} m/s²). The observer (45)-(46) has the error dynamics",
         "$$\\dot{\\tilde p} = \\tilde v - K_1\\tilde p - K_1 w_1,\\quad "
         "\\dot{\\tilde v} = -K_2\\tilde p - K_2 w_1 - R(t) w_2 .$$",
         f"$K_1 = {np.diag(e['K1'])[0]:.4g} I_3$, $K_2 = {np.diag(e['K2'])[0]:.4g} I_3$, poles "
         f"{', '.join(f'{z.real:.4g}{z.imag:+.4g}j' for z in np.asarray(e['error_poles'])[:2])} "
         "(each ×3).",
         f"The Jacobian $A_e$ of the error dynamics depends on $\\Theta$: "
         f"**{e['error_dynamics_depend_on_R']}** (checked structurally on the CasADi graph). "
         "Written in NED, $R(t)$ enters only the noise channel, where $\\|R w_2\\| = \\|w_2\\|$; so "
         f"one $P \\succ 0$ with $A_e^\\top P + P A_e \\preceq -2\\lambda P$, $\\lambda = "
         f"{e['decay_rate']:.4g}$ 1/s, certifies GES for every $R(t)$:",
         f"$$P = {_bm(e['P'], 3)}$$",
         "(Had the velocity error been written in BODY, $\\tilde v^b = R^\\top\\tilde v^n$, the "
         "error dynamics would contain $R(t)$ and $S(\\omega)$ and a common P over all attitudes "
         "would be needed; the orthogonal change of coordinates keeps $V$ unchanged for these "
         "isotropic gains.) The 1 Hz impulse-corrected implementation has spectral radius "
         f"{e['sampled_spectral_radius']:.3g} per fix interval.", "",
         "### 3f Both estimators on one trajectory", "",
         f"{f['duration']:.0f} s, IMU {f['imu_rate_hz']:.0f} Hz, GNSS {f['gnss_rate_hz']:.0f} Hz "
         f"with an outage {f['outage']} s, bias {f['bias_error']['true_bias']} m/s².", "",
         "| | LTV KF (3d) | INS observer (3e) |", "|---|---|---|",
         f"| position RMSE (m) | {f['rmse_position']['kf']['all']:.3g} | "
         f"{f['rmse_position']['ins']['all']:.3g} |",
         f"| position RMSE in outage (m) | {f['rmse_position']['kf']['outage']:.3g} | "
         f"{f['rmse_position']['ins']['outage']:.3g} |",
         f"| velocity RMSE (m/s) | {f['rmse_velocity']['kf']['all']:.3g} | "
         f"{f['rmse_velocity']['ins']['all']:.3g} |",
         f"| cost (ns/step) | {f['ns_per_step']['kf']:.0f} | {f['ns_per_step']['ins']:.0f} |", "",
         f"KF NEES ({f['nees']['runs']} Monte-Carlo runs): average {f['nees']['average']:.3g}, "
         f"95 % bounds [{f['nees']['bounds_95'][0]:.3g}, {f['nees']['bounds_95'][1]:.3g}], "
         f"{100 * f['nees']['fraction_inside']:.0f} % of the instants inside. Bias-estimate error "
         f"at the end {np.abs(f['bias_error']['final']).max():.2g} m/s².", ""]
    L += [f"![{ALT_TEXT[fn]}](figures/{fn})" for fn in files]
    L.append("")
    for k, v in f["comparison"].items():
        L += [f"**{k.replace('_', ' ')}**", ""] + [f"- {s}" for s in v] + [""]
    from gnc_sym.derivations.explain import with_steps

    return with_steps("\n".join(L), result, "3")
