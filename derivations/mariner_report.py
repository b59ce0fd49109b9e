"""Figures and readable text for the Mariner derivations (:mod:`gnc_sym.derivations.mariner`).

Every figure function takes the :class:`gnc_sym.io.Result` of the computation (its ``data`` holds
the arrays), writes PNG files into a folder that the caller has prepared (refusals decided
before, :func:`gnc_sym.io.prepare_out_dir`) and returns the paths. Each file is written to a
temporary name in the same folder and moved onto its name when complete.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

__all__ = ["plot_turning_circle", "plot_zigzag", "plot_identification", "plot_mission",
           "text_nomoto", "text_turning_circle", "text_zigzag", "text_identify", "text_mission"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, folder, name):
    """Write ``fig`` as ``folder/name`` whole or not at all (temporary name, then os.replace)."""
    plt = _plt()
    path = Path(folder) / name
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}.png")
    try:
        fig.savefig(tmp, dpi=120, bbox_inches="tight")
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if tmp.exists():
            tmp.unlink()
    return str(path)


def _idx(name):
    from gnc_sym.derivations.mariner import STATE_NAMES

    return STATE_NAMES.index(name)


# ------------------------------------------------------------------------------------ figures
def plot_turning_circle(res, folder):
    """Track of the turning circle (E right, N up) with advance, transfer, tactical diameter."""
    plt = _plt()
    X, L = res.data["X"], res.data["L"]
    N, E = X[:, _idx("N")], X[:, _idx("E")]
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(E / L, N / L, lw=1.5, label="track")
    ev = res.data["events"]
    for deg, mark in ((90.0, "o"), (180.0, "s")):
        x = ev[deg][1]
        ax.plot(x[_idx("E")] / L, x[_idx("N")] / L, mark, label=f"heading change {deg:g}°")
    ax.axhline(res["advance"] / L, color="0.6", ls=":", lw=1)
    ax.axvline(res["tactical_diameter"] / L, color="0.6", ls=":", lw=1)
    ax.set(xlabel="E / L", ylabel="N / L", aspect="equal",
           title=(f"Mariner turning circle, rudder {res['rudder_deg']:g}° to starboard\n"
                  f"advance {res['advance'] / L:.2f} L, transfer {res['transfer'] / L:.2f} L, "
                  f"tactical diameter {res['tactical_diameter'] / L:.2f} L"))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right")
    return [_save(fig, folder, "turning_circle.png")]


def plot_zigzag(res, folder):
    """Heading and rudder angle of the zig-zag, with the reversal instants and the overshoots."""
    plt = _plt()
    t, X = res.data["t"], res.data["X"]
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(t, np.degrees(X[:, _idx("psi")]), label="heading ψ (deg)")
    ax.plot(t, np.degrees(X[:, _idx("delta")]), label="rudder δ (deg)")
    hd = math.degrees(res.data["heading"])
    for y in (hd, -hd):
        ax.axhline(y, color="0.6", ls=":", lw=1)
    for tr, _x in res.data["reversals"]:
        ax.axvline(tr, color="0.8", lw=1)
    for tp, xp in res.data["peaks"]:
        ax.plot(tp, math.degrees(xp[_idx("psi")]), "kv" if xp[_idx("psi")] > 0 else "k^")
    ax.set(xlabel="t (s)", ylabel="deg",
           title=(f"Mariner {res['rudder_deg']:g}°/{res['heading_deg']:g}° zig-zag: overshoots "
                  f"{res['first_overshoot_deg']:.2f}° and {res['second_overshoot_deg']:.2f}°"))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    return [_save(fig, folder, "zigzag.png")]


def plot_identification(res, folder):
    """Measured and fitted heading of each trial, and the rudder angle."""
    plt = _plt()
    trials = res.data["trials"]
    fig, axes = plt.subplots(len(trials), 1, figsize=(8, 3.2 * len(trials)), squeeze=False)
    for ax, tr in zip(axes[:, 0], trials):
        ax.plot(tr["t"], np.degrees(tr["psi_meas"]), ".", ms=2, color="0.5", label="measured ψ")
        ax.plot(tr["t"], np.degrees(tr["psi_fit"]), lw=1.5, label="fitted Nomoto ψ")
        ax.plot(tr["t"], np.degrees(tr["delta"]), lw=1, label="rudder δ")
        ax.set(xlabel="t (s)", ylabel="deg", title=f"zig-zag, {tr['first']} first")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(f"Identified K = {res['K']:.4g} 1/s, T = {res['T']:.4g} s, offset "
                 f"{res['offset_deg']:.3g}°, residual {res['residual_deg']:.2f}° rms")
    fig.tight_layout()
    return [_save(fig, folder, "identification.png")]


def plot_mission(res, folder):
    """Track of the mission (nonlinear ship, linear prediction), cross-track error and rudder."""
    plt = _plt()
    wps = np.asarray(res["waypoints"])
    d = res.data
    nl, end = d["derived"]["res"], d["derived"]["end"]
    lin = d["linear"]
    files = []
    fig, ax = plt.subplots(figsize=(6.5, 6))
    ax.plot(wps[:, 1], wps[:, 0], "k--", lw=1, label="path")
    for n_, e_ in wps:
        ax.add_patch(plt.Circle((e_, n_), res["design"]["R"], fill=False, color="0.8"))
    ax.plot(nl["E"][:end + 1], nl["N"][:end + 1], lw=1.5, label="nonlinear Mariner")
    ax.plot(lin["E"][:lin["end"] + 1], lin["N"][:lin["end"] + 1], lw=1, ls="-.",
            label="linear Nomoto prediction")
    if "identified" in d:
        r2, e2 = d["identified"]["res"], d["identified"]["end"]
        ax.plot(r2["E"][:e2 + 1], r2["N"][:e2 + 1], lw=1, label="nonlinear, identified design")
    ax.set(xlabel="E (m)", ylabel="N (m)", aspect="equal", title="Mariner waypoint mission")
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    files.append(_save(fig, folder, "mission_track.png"))
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    axes[0].plot(nl.t[:end + 1], d["derived"]["y_e"], label="nonlinear")
    axes[0].plot(lin["t"][:lin["end"] + 1], lin["y_e"], ls="-.", label="linear prediction")
    axes[0].set(ylabel="y_e (m)")
    axes[1].plot(nl.t[:end], np.degrees(nl.outputs["delta_c"][:end]), lw=1, label="command")
    axes[1].plot(nl.t[:end + 1], np.degrees(nl["delta"][:end + 1]), lw=1, label="rudder δ")
    axes[1].set(xlabel="t (s)", ylabel="deg")
    for a in axes:
        a.grid(True, alpha=0.3)
        a.legend(loc="best", fontsize=8)
    files.append(_save(fig, folder, "mission_cross_track_rudder.png"))
    return files


# ------------------------------------------------------------------------------------ text
def text_nomoto(res):
    """The derived Nomoto model beside the published values."""
    lines = ["Mariner: second-order Nomoto model r/δ = K(1 + T3 s)/((1 + T1 s)(1 + T2 s)) "
             "from the linearisation"]
    for k, unit in (("K", "1/s"), ("T1", "s"), ("T2", "s"), ("T3", "s"), ("T", "s")):
        lines.append(f"  {k:3s} = {res[k]:10.5g} {unit:4s} published {res['published'][k]:8.4g}"
                     f"  ({100 * res['rel_diff'][k]:+.2f} %)")
    lines.append(f"  K (symbolic) = {res['symbolic']['K']}")
    lines.append(f"  r/δ = {res['transfer_function']}")
    return "\n".join(lines)


def _imo_lines(imo):
    out = []
    for k, c in imo.items():
        if isinstance(c, dict):
            verdict = "pass" if c["pass"] else "FAIL"
            note = "" if c["applies"] else " (the standard's rudder is 35 deg)"
            out.append(f"  IMO {k}: {c['value']:.4g} {c['unit']} <= {c['limit']:.4g}: {verdict}, "
                       f"margin {c['margin']:.4g} {c['unit']}{note}")
    return out


def text_turning_circle(res):
    """Turning-circle metrics and the IMO verdicts."""
    L = res["imo"]["L"]
    lines = [f"Mariner turning circle, rudder {res['rudder_deg']:g} deg to starboard"]
    for k in ("advance", "transfer", "tactical_diameter", "steady_radius"):
        lines.append(f"  {k:18s} {res[k]:9.2f} m  ({res[k] / L:.3f} L)")
    return "\n".join(lines + _imo_lines(res["imo"]))


def text_zigzag(res):
    """Zig-zag overshoots and the IMO verdicts."""
    lines = [f"Mariner {res['rudder_deg']:g}/{res['heading_deg']:g} zig-zag (starboard first)",
             f"  first overshoot  {res['first_overshoot_deg']:.3f} deg at "
             f"t = {res['first_overshoot_time']:.2f} s",
             f"  second overshoot {res['second_overshoot_deg']:.3f} deg at "
             f"t = {res['second_overshoot_time']:.2f} s",
             f"  rudder reversals at t = {', '.join(f'{t:.2f}' for t in res['reversal_times'])} s"]
    return "\n".join(lines + _imo_lines(res["imo"]))


def text_identify(res):
    """Identified Nomoto model, its uncertainty and the comparison with the derived one."""
    d = res["derived"]
    return "\n".join([
        "Mariner: first-order Nomoto T r' + r = K (δ + δ0) identified from zig-zag trials",
        f"  K  = {res['K']:.5g} ± {res['std']['K']:.2g} 1/s   (derived {d['K']:.5g})",
        f"  T  = {res['T']:.5g} ± {res['std']['T']:.2g} s     (derived {d['T']:.5g})",
        f"  δ0 = {res['offset_deg']:.4g} ± {res['std']['offset_deg']:.2g} deg",
        f"  K/T = {res['K_over_T']:.5g} 1/s^2 (derived {d['K_over_T']:.5g}, "
        f"{100 * res['rel_diff']['K_over_T']:+.1f} %)",
        f"  heading residual {res['residual_deg']:.3f} deg rms",
        "  " + res["identifiability"]["statement"]])


def text_mission(res):
    """Mission summary: nonlinear ship beside the linear prediction."""
    d = res["design"]
    lines = [f"Mariner waypoint mission: Kp = {d['Kp']:.4g}, Kd = {d['Kd']:.4g} s, "
             f"Delta = {d['Delta']:.0f} m, R = {d['R']:.0f} m (from T = {d['T']:.4g} s, "
             f"K = {d['K']:.4g} 1/s)"]
    for name in ("nonlinear", "linear"):
        s = res[name]
        lines.append(f"  {name:9s}: {s['waypoints_reached']}/{s['waypoints_total']} waypoints, "
                     f"max |y_e| {s['max_cross_track']:.1f} m (overshoot {s['max_overshoot']:.1f}"
                     f" m), max |δ_c| {s['max_abs_rudder_deg']:.1f} deg, "
                     f"mean {s['mean_abs_rudder_deg']:.2f} deg, {s['time']:.0f} s")
    return "\n".join(lines)
