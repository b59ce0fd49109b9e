"""Problem 1 presented: the readable answers (:func:`text`), the report section with LaTeX and figures
(:func:`report`) and the 1g block diagram (:func:`draw_block_diagram`).

The reasoning is in :mod:`gnc_sym.derivations.problem1`; this module only formats its results
(docs/PROTOCOL.md: a problem's presentation lives beside its derivation, never inside it).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import sympy as sp

from gnc_sym.io import savefig_atomic
from gnc_sym.derivations.fmt import bmatrix as _bm, num as _fmt, poly_latex, vec as _vec
from gnc_sym.linear import StateSpace, c2d
from gnc_sym.derivations.problem1 import PRINTED, _ZETA, _is_exam, loop_blocks, waypoint_mission

__all__ = ["text", "report", "draw_block_diagram"]


def _poly_ltx(poly_expr, var="s"):
    """LaTeX of a polynomial in ``var`` with this problem's symbol names."""
    return poly_latex(poly_expr, var, coef_latex=_ltx)


def draw_block_diagram(lb, path, title=None):
    """Draw the block diagram of :func:`loop_blocks` into the PNG ``path`` (exam 1g).

    One box per Model of the composition, in loop order; an arrow for every signal
    (a block output whose name is an input of another block): forward signals straight,
    feedback signals routed below. Nothing about the loop is typed here. The layout follows the
    guidance-autopilot-vessel loop of [F21] Ch. 12 (exam Figure 2).
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import FancyBboxPatch

    blocks = lb["blocks"]
    names = [b["name"] for b in blocks]
    n = len(blocks)
    w, h, gap = 2.6, 1.2, 1.3
    xs = {b["name"]: i * (w + gap) for i, b in enumerate(blocks)}
    fig = Figure(figsize=(2.9 * n + 1, 4.2))  # no pyplot: the caller's backend is left alone
    ax = fig.subplots()
    for b in blocks:
        x0 = xs[b["name"]]
        ax.add_patch(FancyBboxPatch((x0, 0), w, h, boxstyle="round,pad=0.05",
                                    fc="#e8f0fb" if not b["dynamic"] else "#fdf0e0", ec="k"))
        ax.text(x0 + w / 2, h / 2, b["label"], ha="center", va="center", fontsize=9)
        if b["params"]:
            ax.text(x0 + w / 2, h + 0.12, "param: " + ", ".join(b["params"]), ha="center",
                    va="bottom", fontsize=7, color="0.4")
    below = 0
    for src, dst, sig in lb["signals"]:
        i, j = names.index(src), names.index(dst)
        label = {"psi_d": r"$\psi_d$", "psi": r"$\psi$", "r": "$r$", "delta": r"$\delta$",
                 "y_e": "$y_e$"}.get(sig, sig)
        if j == i + 1:  # forward, straight
            ax.annotate("", xy=(xs[dst], h / 2), xytext=(xs[src] + w, h / 2),
                        arrowprops={"arrowstyle": "->"})
            ax.text(xs[src] + w + gap / 2, h / 2 + 0.08, label, ha="center", va="bottom")
        else:  # feedback or skip: routed below
            below += 1
            yb = -0.35 * below
            x_from = xs[src] + w * (0.35 + 0.1 * below)
            x_to = xs[dst] + w * (0.65 - 0.1 * below)
            ax.plot([x_from, x_from, x_to], [0, yb, yb], "k-", lw=1)
            ax.annotate("", xy=(x_to, 0), xytext=(x_to, yb), arrowprops={"arrowstyle": "->"})
            ax.text((x_from + x_to) / 2, yb + 0.03, label, ha="center", va="bottom", fontsize=9)
    if title:
        ax.set_title(title, fontsize=10)
    ax.set_xlim(-0.5, n * (w + gap) - gap + 0.5)
    ax.set_ylim(-0.4 * (below + 1), h + 0.6)
    ax.axis("off")
    # fixed margins: tight_layout would draw the figure twice
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.03, top=0.92)
    savefig_atomic(fig, path, force=True, dpi=120)


_LATEX_NAMES = {sp.Symbol("Kp"): "K_p", sp.Symbol("Kd"): "K_d"}


def _ltx(expr):
    e = sp.sympify(expr) if isinstance(expr, str) else expr
    return sp.latex(e.subs(_ZETA, sp.Symbol("zeta")), symbol_names=_LATEX_NAMES)


def text(result):
    """Readable answers for the terminal (one block per sub-question)."""
    r = result
    a, b, c, d, e, f, g, h = (r[k] for k in ("1a", "1b", "1c", "1d", "1e", "1f", "1g", "1h"))
    L = ["Problem 1 — ship path following", ""]
    L += ["1a  steady turning: r = K*delta = %s rad/s, R = U/|K*delta| = %s m (exact %s)"
          % (_fmt(a["turning_rate"]), _fmt(a["turning_radius"]), a["turning_radius_exact"])]
    L += ["1b  psi_dot = %s,  y_e_dot = %s, assuming:" % (b["psi_dot"], b["y_e_dot"])]
    L += ["      - " + s for s in b["assumptions"]]
    L += ["1c  x = %s, A = %s, b = %s, c = %s" % (c["states"], np.asarray(c["A"]).tolist(),
                                                  _vec(c["b"]), _vec(c["c"])),
          "      Bryson: Q = c q c^T, q = 1/y_e_max^2 = %s, R = 1/delta_max^2 = %s (ERRATA 3)"
          % (_fmt(c["q"]), _fmt(c["R"])),
          "      delta = -K x, K = %s; poles %s" % (_vec(c["K"]), _vec(c["poles"], 4))]
    L += ["1d  x_a = %s, b_a = %s (4x1, ERRATA 4), c_a = %s" % (d["states"], _vec(d["b"]),
                                                                _vec(d["c"])),
          "      Q_a = diag%s, R = %s, K = %s; poles %s" % (_vec(np.diag(d["Q"])), _fmt(d["R"]),
                                                          _vec(d["K"]), _vec(d["poles"], 4)),
          "      weighting only c_a is refused (ERRATA 5): %s" % d["c_a_only_refused"]]
    L += ["1e  f(y_e, U) = %s; equilibrium y_e = %s; linearised y_e_dot = %s;"
          % (e["f"], _fmt(e["equilibrium"]), e["linearised"]),
          "      exponentially stable if %s (nonlinear: %s, ERRATA 6)"
          % (e["exponentially_stable_if"], e["nonlinear"])]
    L += ["1f  omega_n = %s, Kp = %s, Kd = %s, bandwidth |H| = 1/sqrt(2) at %s rad/s"
          % (_fmt(f["omega_n"]), _fmt(f["Kp"]), _fmt(f["Kd"]), _fmt(f["bandwidth"], 8)),
          "      exact: omega_n = %s, Kp = %s, Kd = %s"
          % (f["exact"]["omega_n"], f["exact"]["Kp"], f["exact"]["Kd"])]
    if "printed" in f:
        pr = f["printed"]
        L += ["      printed: omega_n = %s, Kp = %s, Kd = %s (bandwidth %s rad/s; ERRATA 7-10)"
              % (pr["omega_n"], pr["Kp"], pr["Kd"], _fmt(pr["bandwidth"], 5))]
    L += ["1g  loop: " + "; ".join(f"{s} -> {t} [{sig}]" for s, t, sig in g["signals"])]
    L += ["1h  lookahead = %s m, acceptance radius = %s m (full-rudder turning radius %s m)"
          % (_fmt(h["lookahead"], 5), _fmt(h["acceptance_radius"], 5),
             _fmt(h["turning_radius"], 5)),
          "      mission in %s: %s of %s waypoints reached; largest |y_e| of the run "
          "(corners included) %s m, largest overshoot after crossing a leg %s m"
          % ("generated C" if h["backend"] == "c" else "the CasADi VM (no C compiler)",
             h["waypoints_reached"], h["waypoints_total"], _fmt(h["max_cross_track"], 4),
             _fmt(h["max_overshoot"], 4))]
    return "\n".join(L)


def _lqr_figure(result, path):
    """y_e(t) of the linear 1c and 1d loops: from y_e(0) = 5 y_e,max, and under a rudder offset."""
    from matplotlib.figure import Figure

    y0 = 5 * result["params"]["y_e_max"]
    dist = math.radians(5.0)
    t = np.linspace(0, 600, 301)
    fig = Figure(figsize=(10, 3.4))
    axes = fig.subplots(1, 2)
    for ax, (yy, dd, title) in zip(axes, ((y0, 0.0, f"$y_e(0)$ = {y0:g} m"),
                                          (0.0, dist, "constant rudder offset d = 5°"))):
        for lab, blk in (("LQR (1c)", result["1c"]), ("LQR + integral (1d)", result["1d"])):
            A, b, K = (np.asarray(blk[k], float) for k in ("A", "b", "K"))
            n, iy = A.shape[0], blk["states"].index("y_e")
            # ẋ = (A − b K) x + b d with d constant: exact under a zero-order hold of d,
            # x_{k+1} = Φ x_k + Γ d (linear.c2d)
            zoh = c2d(StateSpace(A - np.outer(b, K), b[:, None]), t[1] - t[0])
            x0 = np.zeros(n)
            x0[iy] = yy
            xs = [x0]
            for _ in t[1:]:
                xs.append(zoh.A @ xs[-1] + zoh.B[:, 0] * dd)
            ax.plot(t, [x[iy] for x in xs], label=lab)
        ax.axhline(0, color="0.6", lw=0.8, label="$y_e = 0$ (on the path)")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("$y_e$ (m)")
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=8)
    # fixed margins: tight_layout would draw the figure twice
    fig.subplots_adjust(left=0.08, right=0.985, bottom=0.17, top=0.9, wspace=0.17)
    savefig_atomic(fig, path, force=True, dpi=110)


def report(result, fig_dir):
    """Markdown section for Problem 1 (LaTeX in $…$), figures written into ``fig_dir``.

    Figures are linked as ``figures/<file>.png``; where the printed solution differs from the exact
    result both are shown with the ERRATA item number.
    """
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    r = result
    p = r["params"]
    a, b, c, d, e, f, g, h = (r[k] for k in ("1a", "1b", "1c", "1d", "1e", "1f", "1g", "1h"))
    L = []
    L += ["Parameters: " + ", ".join(f"`{k}` = {_fmt(v)}" for k, v in p.items()), ""]

    L += ["### 1a Steady-state turning", "",
          "Setting $\\dot r = 0$ in the Nomoto model $T\\dot r + r = K\\delta$ (solved by the model's "
          f"steady state and by SymPy): $r_{{ss}} = {_ltx(a['turning_rate_formula'])}$, so the ship "
          f"turns on a circle of radius $R = U/r_{{ss}} = {_ltx(a['turning_radius_formula'])}$.", "",
          f"For $U$ = {_fmt(p['U'])} m/s, $K$ = {_fmt(p['K'])} 1/s, $\\delta$ = {_fmt(p['delta_deg'])}°: "
          f"$r_{{ss}}$ = {_fmt(a['turning_rate'])} rad/s and "
          f"**$R = {_ltx(a['turning_radius_exact'])}$ = {a['turning_radius']:.2f} m**.", ""]
    if _is_exam(p, ("U", "K", "delta_deg")):
        L += [f"Printed: ≈ {PRINTED['turning_radius']:g} m — correct (ERRATA 2 only fixes the typo "
              "\"Turing\").", ""]

    L += ["### 1b Reduced kinematics", "",
          "From the 6-DOF kinematics $\\dot\\eta = J_\\Theta(\\eta)\\nu$ (with ERRATA 1's corrected "
          "$\\dot E$ row), for a path along the North axis ($y_e = E$):", "",
          f"$$\\dot E = {_ltx(b['E_dot_full'])}$$", "",
          f"$$\\dot\\psi = {_ltx(b['psi_dot_full'])}$$", "",
          "reduced by the small-angle helper to "
          f"**$\\dot\\psi = {_ltx(b['psi_dot'])}$, $\\dot y_e = {_ltx(b['y_e_dot'])}$**, under:", ""]
    L += [f"- {s}" for s in b["assumptions"]] + [""]

    L += ["### 1c LQR for the cross-track error", "",
          "Linearising the cross-track model $\\dot y_e = U\\sin(\\psi-\\chi_p)$, $\\dot\\psi = r$, "
          "$\\dot r = (K\\delta - r)/T$ at $y_e=\\psi=r=\\delta=\\chi_p=0$ (exact Jacobians), "
          "$x = [y_e, \\psi, r]^\\top$:", "",
          f"$$A = {_ltx(c['A_symbolic'])} = {_bm(c['A'])},\\quad b = {_ltx(c['b_symbolic'])} = "
          f"{_bm(c['b'])},\\quad c = {_bm(c['c'])}$$", "",
          "The optimal regulator minimises $J = \\int_0^\\infty (q\\,y_e^2 + R\\,\\delta^2)\\,dt$; "
          "its law is $\\delta = -R^{-1}b^\\top P x = -Kx$ with $P$ the stabilising solution of", "",
          "$$PA + A^\\top P - P b R^{-1} b^\\top P + c\\,q\\,c^\\top = 0.$$", "",
          "The printed $c\\,Q\\,c^\\top$ with $Q = \\mathrm{diag}(q_1,q_2,q_3)$ does not fit "
          "dimensionally (ERRATA 3): the output weight is the scalar $q$, so the state weight is "
          "$c\\,q\\,c^\\top = \\mathrm{diag}(q,0,0)$, only semidefinite but enough because "
          f"$(A, c^\\top)$ is observable.", "",
          "**Weights by Bryson's rule**: $q = 1/y_{e,\\max}^2$, $R = 1/\\delta_{\\max}^2$ — each "
          "term of $J$ is 1 when its signal reaches the largest value we accept. With "
          f"$y_{{e,\\max}}$ = {_fmt(p['y_e_max'])} m and $\\delta_{{\\max}}$ = "
          f"{_fmt(p['delta_max_deg'])}°: $q$ = {_fmt(c['q'])}, $R$ = {_fmt(c['R'])}. "
          "A larger $R$ (or smaller $\\delta_{\\max}$) saves rudder; a larger $q$ tracks tighter.", "",
          f"$$Q = {_bm(c['Q'])},\\quad K = {_bm(np.atleast_2d(c['K']))},\\quad "
          f"P = {_bm(c['P'])}$$", "",
          "closed-loop poles: " + ", ".join(f"${_fmt(z, 4)}$" for z in c["poles"]) +
          f" (Riccati residual {c['riccati_residual']:.1e}).", ""]

    _lqr_figure(r, fig_dir / "p1_lqr_response.png")
    L += ["### 1d LQR with integral action", "",
          "Augment with $\\dot z = y_e$, $x_a = [z, y_e, \\psi, r]^\\top$ "
          "(`augment_integral`):", "",
          f"$$A_a = \\begin{{bmatrix}} 0 & c^\\top \\\\ 0 & A \\end{{bmatrix}} = {_bm(d['A'])},\\quad "
          f"b_a = \\begin{{bmatrix}} 0 \\\\ b \\end{{bmatrix}} = {_bm(d['b'])},\\quad "
          f"c_a = {_bm(d['c'])}$$", "",
          "$b_a$ is 4×1 (ERRATA 4: printed with three rows). $c_a$ is correct, but weighting only "
          "$y_e = c_a^\\top x_a$ ($Q_a = c_a q c_a^\\top$) leaves the integrator mode undetectable: "
          f"the PBH rank at $s = 0$ is {d['pbh_rank_at_0_c_a_only']} < 4 and the design is refused "
          f"(ERRATA 5) — *{d['c_a_only_refused']}*. So the integral state is weighted too, by "
          f"Bryson's rule $q_z = 1/z_{{\\max}}^2$ with $z_{{\\max}}$ = {_fmt(p['z_max'])} m·s:", "",
          f"$$Q_a = {_bm(d['Q'])},\\quad R = {_fmt(d['R'])},\\quad "
          f"K = {_bm(np.atleast_2d(d['K']))}$$", "",
          f"$$P = {_bm(d['P'])}$$", "",
          "closed-loop poles: " + ", ".join(f"${_fmt(z, 4)}$" for z in d["poles"]) + ".", "",
          "![Cross-track error y_e(t) of the linear LQR (1c) and LQR-with-integral (1d) loops, "
          "from an initial offset and under a constant rudder offset](figures/p1_lqr_response.png)",
          "",
          "*Figure (linear models): both loops bring an initial offset back; under a constant "
          "rudder offset only the integral state removes the steady cross-track error "
          "(plain LQR: y_e → d/K_1).*", ""]

    L += ["### 1e LOS guidance: cross-track dynamics", "",
          "Composing the LOS law $\\psi_d = \\tan^{-1}(-K_p y_e)$ with the cross-track model "
          "($\\chi_p = 0$), setting $\\psi = \\psi_d$ and simplifying with "
          "$\\sin(\\tan^{-1}x) = x/\\sqrt{1+x^2}$ (SymPy):", "",
          f"$$\\dot y_e = f(y_e, U) = {_ltx(e['f'])}$$", "",
          f"Equilibrium ($f = 0$): **$y_e = {_fmt(e['equilibrium'])}$**. Linearised: "
          f"**$\\dot y_e = {_ltx(e['linearised'])}$**, exponentially stable iff "
          f"**${_ltx(e['exponentially_stable_if'])}$**, i.e. $U > 0$ and $K_p > 0$ "
          f"(here $-UK_p$ = {_fmt(e['linearised_rate'])} 1/s with $K_p$ = {_fmt(p['Kp_los'])} 1/m).",
          "",
          f"With $V = y_e^2/2$, $\\dot V = {_ltx(e['V_dot'])} < 0$ for $y_e \\neq 0$: the nonlinear "
          f"equilibrium is GAS and locally ES, but **not GES**, because "
          f"$\\lim_{{y_e\\to\\infty}} f = {_ltx(e['f_limit'])}$: $|\\dot y_e| < U$ (ERRATA 6). "
          "This LOS gain $K_p = 1/\\Delta$ is not the PD gain of 1f.", ""]

    Kp_t, Kd_t = _ltx(f["formulas"]["Kp"]), _ltx(f["formulas"]["Kd"])
    L += ["### 1f PD heading autopilot by pole placement", "",
          "With $\\delta = -K_p(\\psi-\\psi_d) - K_d r$ on $T\\dot r + r = K\\delta$, "
          "$\\dot\\psi = r$ (the CasADi model, translated):", "",
          f"$$\\frac{{\\psi}}{{\\psi_d}}(s) = \\frac{{{_ltx(f['transfer_numerator'])}}}"
          f"{{{_poly_ltx(f['char_poly'])}}}$$", "",
          "— numerator $KK_p/T$, so the DC gain is 1 (ERRATA 7: printed $KK_p$). Matching "
          f"${_poly_ltx(f['char_poly'])}$ with $s^2 + 2\\zeta\\omega_n s + \\omega_n^2$ "
          f"coefficient by coefficient: $K_p = {Kp_t}$, $K_d = {Kd_t}$.", "",
          "The −3 dB bandwidth ($|H| = 1/\\sqrt2$, i.e. −3.0103 dB, ERRATA 10) of the "
          "second-order loop gives, solved by SymPy,", "",
          f"$$\\omega_n = {_ltx(f['formulas']['omega_n'])}.$$", "",
          f"For $\\zeta$ = {_fmt(p['zeta'])}, $\\omega_b$ = {_fmt(p['omega_b'])} rad/s, "
          f"$T$ = {_fmt(p['T'])} s, $K$ = {_fmt(p['K'])} 1/s:", "",
          f"$$\\omega_n = {_ltx(f['exact']['omega_n'])} = {f['omega_n']:.6f},\\quad "
          f"K_p = {_ltx(f['exact']['Kp'])} = {f['Kp']:.4f},\\quad "
          f"K_d = {_ltx(f['exact']['Kd'])} = {f['Kd']:.4f}$$", "",
          f"The designed loop's bandwidth, found where $|H(j\\omega)| = 1/\\sqrt2$: "
          f"**{f['bandwidth']:.6f} rad/s**.", ""]
    if "printed" in f:
        pr = f["printed"]
        L += ["| | printed | exact | ERRATA |", "|---|---|---|---|",
              f"| ζ | {PRINTED['zeta']} | {_fmt(p['zeta'])} | 8 |",
              f"| numerator of ψ/ψ_d | $KK_p$ | $KK_p/T$ | 7 |",
              f"| ω_n (rad/s) | {pr['omega_n']} | {f['omega_n']:.6f} | 9 |",
              f"| K_p | {pr['Kp']} | {f['Kp']:.4f} ({100 * pr['Kp_rel_error']:+.2f} %) | 9 |",
              f"| K_d | {pr['Kd']} | {f['Kd']:.4f} ({100 * pr['Kd_rel_error']:+.2f} %) | 9 |",
              f"| bandwidth (rad/s) | {pr['bandwidth']:.4f} | {f['bandwidth']:.6f} | 9, 10 |", "",
              "The printed gains follow from rounding $\\omega_n$ to 0.47 in the exact formulas "
              f"($K_p$ = {pr['from_rounded_omega_n']['Kp']:.3f}, $K_d$ = "
              f"{pr['from_rounded_omega_n']['Kd']:.3f}). The printed ζ = 0.1 is refused: "
              f"*{f.get('printed_zeta_refused')}*", ""]

    draw_block_diagram(loop_blocks(), fig_dir / "p1_block_diagram.png",
                 "LOS guidance + PD autopilot + ship, drawn from the composed CasADi Functions")
    L += ["### 1g Block diagram", "",
          "The loop is composed from CasADi Functions — each box below is one of them, and the "
          "arrows are found by matching output names to input names:", "",
          "![Block diagram of the path-following loop](figures/p1_block_diagram.png)", ""]
    L += [f"- `{bl['name']}`: inputs {', '.join(bl['inputs'])}; parameters "
          f"{', '.join(bl['params'])}; outputs {', '.join(bl['outputs'])}"
          f"{' (integrated)' if bl['dynamic'] else ''}" for bl in g["blocks"]] + [""]

    L += ["### 1h Several straight-line segments", "",
          "The path is a list of waypoints; the active segment is from waypoint $k$ to $k+1$ with "
          "$\\chi_p = \\mathrm{atan2}(E_{k+1}-E_k, N_{k+1}-N_k)$. The path manager switches to the "
          "next waypoint inside the circle of acceptance", "",
          "$$[N_{k+1} - N(t)]^2 + [E_{k+1} - E(t)]^2 \\le R^2,$$", "",
          "the cross-track error along the segment is "
          "$y_e = -(N-N_k)\\sin\\chi_p + (E-E_k)\\cos\\chi_p$ and the lookahead LOS law gives "
          "$\\chi_d = \\chi_p + \\chi_r(y_e)$, $\\chi_r = \\tan^{-1}(-y_e/\\Delta)$ (with crab-angle "
          "compensation $\\psi_d = \\chi_d - \\beta_c$ under a current); the PD autopilot of 1f "
          "tracks $\\psi_d$ (angles wrapped with `ssa`).", "",
          "**Δ and R from the turning ability** (ERRATA 11: \"2 ship lengths\" is not enough "
          "for a slow-turning ship, whose heading loop with a saturated rudder oscillates past "
          "every circle): the tightest steady turn at full rudder is "
          f"$R_{{turn}} = U/(|K|\\delta_{{\\max}})$ = {h['turning_radius']:.1f} m (1a's formula) "
          f"and the yaw rate builds up over about $UT$ = {p['U'] * p['T']:.0f} m; the mission "
          "scales both with them ($R = R_{turn} + UT$, $\\Delta = 2R$ unless given), and the "
          "along-track test $s \\ge L_k - R$ is the fallback switch. Here "
          f"**Δ = {h['lookahead']:.1f} m, R = {h['acceptance_radius']:.1f} m** "
          f"(legs of {_fmt(min(np.hypot(*np.diff(np.asarray(h['waypoints']), axis=0).T)), 5)} m "
          "or more).", ""]
    m = getattr(r, "data", {}).get("mission")
    if m is None:   # answers without their arrays (e.g. read back from JSON): simulate again
        m = waypoint_mission(p)
    _mission_figure(m, fig_dir / "p1_mission.png")
    where = "generated C" if m["backend"] == "c" else "the CasADi VM (no C compiler found)"
    L += [f"Simulated in {where}, RK4 with h = 0.1 s, rudder saturated at "
          f"±{_fmt(p['delta_max_deg'])}°: **{h['waypoints_reached']} of {h['waypoints_total']} "
          f"waypoints reached** in {h['time']:.0f} s. Largest cross-track error over the whole "
          f"run, corners included: **{h['max_cross_track']:.1f} m** — right after each switch "
          f"inside the circle of acceptance the ship is up to R = {h['acceptance_radius']:.0f} m "
          "off the new leg, so this number measures the corners, not the path keeping. "
          + (f"Path keeping: once the ship has crossed a leg's line it overshoots it by at most "
             f"**{h['max_overshoot']:.1f} m**"
             if h["max_overshoot"] > 0 else
             "Path keeping: the ship never crosses a leg's line (**no overshoot**, 0 m); it "
             "closes on each new leg from one side")
          + "; its distance from the active leg just before each switch is "
          + ", ".join(f"{v:.1f}" for v in h["cross_track_before_switch"]) + " m.", "",
          "![1h waypoint mission: the ship's track against the path and the circles of "
          "acceptance, and its cross-track error and rudder angle over time]"
          "(figures/p1_mission.png)", ""]
    from gnc_sym.derivations.explain import with_steps

    return with_steps("\n".join(L), result, "1")


def _mission_figure(m, path):
    """Track, cross-track error and rudder of the 1h mission."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    wp = np.asarray(m["waypoints"])
    fig = Figure(figsize=(11, 4.4))
    ax1, ax2 = fig.subplots(1, 2)
    ax1.plot(wp[:, 1], wp[:, 0], "k--", lw=0.8, label="path")
    for j, (n_, e_) in enumerate(wp):
        ax1.add_patch(Circle((e_, n_), m["acceptance_radius"], fill=False, color="0.6",
                                 lw=0.8, label="circle of acceptance"))
        ax1.annotate(f"wp {j}", (e_, n_), textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax1.plot(m["E"], m["N"], label="ship")
    ax1.set_xlabel("E (m)")
    ax1.set_ylabel("N (m)")
    ax1.set_aspect("equal")
    by_label = dict(zip(*ax1.get_legend_handles_labels()[::-1]))   # one entry per kind
    ax1.legend(by_label.values(), by_label.keys(), loc="best", fontsize=8)
    ax1.set_title(f"Δ = {m['lookahead']:.0f} m, R = {m['acceptance_radius']:.0f} m")
    ax2.plot(m["t"], m["y_e"], label="$y_e$ (m)")
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("$y_e$ (m)")
    ax3 = ax2.twinx()
    ax3.plot(m["t"][:-1], np.degrees(m["delta"]).ravel()[: len(m["t"]) - 1], color="C1", lw=0.8)
    ax3.set_ylabel("δ (deg)", color="C1")
    ax2.set_title("cross-track error and rudder")
    # fixed margins: tight_layout would draw the figure twice
    fig.subplots_adjust(left=0.06, right=0.925, bottom=0.13, top=0.915, wspace=0.16)
    savefig_atomic(fig, path, force=True, dpi=110)
