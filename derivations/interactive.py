"""Interactive loops for teaching: ipywidgets sliders that re-simulate a closed loop and redraw.

- :func:`ship_loop`: the ship-waypoints loop (Nomoto ship, lookahead LOS, PD autopilot designed
  from ζ and ω_b by pole placement, exam 1e-1h) with sliders T, K, ζ, ω_b, U, Δ; it draws the
  path in the (E, N) plane and the cross-track error.
- :func:`uav_altitude_loop`: the UAV's backstepping altitude loop (exam 2b-2d) with sliders k1, k2,
  V_a; it draws the altitude and the elevator.

Every slider is a *parameter* of a loop compiled once: a move re-runs the compiled-once C driver
(:func:`gnc_sym.simulate.simulate` with a named step, i.e. :func:`gnc_sym.simulate.compile_run`)
with new parameter values; nothing is generated or compiled again
(:func:`gnc_sym.codegen.stats` counts it). A design the sliders make impossible (e.g. a PD loop
that would need K_d < 0) is shown as the refusal's message in the figure, not raised.

In a notebook: ``ship_loop()`` displays itself; ``.sliders`` holds the widgets by parameter name,
``.update()`` re-runs and redraws (the sliders' callback), ``.figure`` the matplotlib figure.
"""
from __future__ import annotations

import functools

import numpy as np

from gnc_sym.errors import DesignError, ParameterError

__all__ = ["LoopExplorer", "ship_loop", "uav_altitude_loop"]


class LoopExplorer:
    """Sliders (ipywidgets) wired to a simulate-and-draw function.

    Parameters
    ----------
    sliders : dict
        parameter name -> ``ipywidgets`` slider; a change of ``value`` calls :meth:`update`.
    run : callable
        ``run(values) -> dict`` of what to draw (``values``: parameter name -> slider value);
        raises ParameterError / DesignError for a refused combination.
    draw : callable
        ``draw(axes, data)`` draws ``run``'s result on the figure's axes (cleared before).
    title : str
    """

    def __init__(self, sliders, run, draw, title, ncols=2):
        import ipywidgets as w
        import matplotlib.pyplot as plt

        self.sliders, self._run, self._draw, self.title = dict(sliders), run, draw, title
        self.figure, axes = plt.subplots(1, ncols, figsize=(10, 4))
        self.axes = list(np.atleast_1d(axes))
        plt.close(self.figure)   # shown through the Output widget, not by pyplot
        self.output = w.Output()
        self.runs, self.last, self.error = 0, None, None
        for s in self.sliders.values():
            s.observe(self._changed, names="value")
        self.widget = w.VBox([w.HBox(list(self.sliders.values())[:3]),
                              w.HBox(list(self.sliders.values())[3:]), self.output])
        self.update()

    def values(self):
        """The sliders' values by parameter name."""
        return {n: float(s.value) for n, s in self.sliders.items()}

    def _changed(self, change):
        self.update()

    def update(self):
        """Re-simulate with the sliders' values and redraw (the sliders' callback)."""
        for ax in self.axes:
            ax.clear()
        try:
            self.last, self.error = self._run(self.values()), None
            self._draw(self.axes, self.last)
        except (ParameterError, DesignError) as e:
            self.last, self.error = None, str(e)
            self.axes[0].text(0.02, 0.5, f"refused: {e}", wrap=True, transform=self.axes[0].transAxes)
        self.figure.suptitle(self.title)
        self.runs += 1
        from IPython.display import display

        self.output.clear_output(wait=True)
        with self.output:
            display(self.figure)

    def _ipython_display_(self):
        from IPython.display import display

        display(self.widget)


def _slider(name, value, lo, hi, step, description=None):
    import ipywidgets as w

    return w.FloatSlider(value=value, min=lo, max=hi, step=step, description=description or name,
                         continuous_update=False, readout_format=".3g")


# ------------------------------------------------------------------------------------------------
# ship
# ------------------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def _ship_step(h, R):
    """The ship-waypoints loop's step (built once; its parameters are run-time values)."""
    from gnc_sym.derivations import ship_scenarios as sc
    from gnc_sym.guidance import WaypointManager

    wpm = WaypointManager(sc.WAYPOINTS, R, cyclic=True, name="R")
    return sc.closed_loop_step(wpm, h, outputs=("delta", "y_e")), wpm


def ship_loop(steps=6000, h=0.1, R=100.0, delta_max_deg=35.0):
    """Sliders T, K, ζ, ω_b, U, Δ on the ship-waypoints loop (DESIGN.md ``ship-waypoints``).

    The PD gains follow from ζ, ω_b by pole placement (:func:`ship_scenarios.pd_gains`:
    :math:`K_p = T\\omega_n^2/K`, :math:`K_d = (2\\zeta\\omega_n T - 1)/K`), then ``steps`` RK4 steps
    of length ``h`` run through the compiled-once driver. Returns a :class:`LoopExplorer`.
    """
    import math

    from gnc_sym.derivations import ship_scenarios as sc
    from gnc_sym.simulate import simulate

    step, wpm = _ship_step(float(h), float(R))
    x0 = {"N": wpm.waypoints[0][0], "E": wpm.waypoints[0][1], "psi": 0.0, "r": 0.0,
          "waypoint": 1.0}

    def run(v):
        _wn, Kp, Kd = sc.pd_gains(v["T"], v["K"], v["zeta"], v["omega_b"])
        p = {"T": v["T"], "K": v["K"], "U": v["U"], "Delta": v["Delta"], "R": R, "Kp": Kp,
             "Kd": Kd, "delta_max": math.radians(delta_max_deg)}
        res = simulate(step, x0, steps, params=p)
        return {"t": res.t, "N": res["N"], "E": res["E"], "y_e": res["y_e"], "Kp": Kp, "Kd": Kd}

    def draw(axes, d):
        wp = np.array(wpm.waypoints + wpm.waypoints[:1])
        axes[0].plot(wp[:, 1], wp[:, 0], "k--", lw=0.8, label="path")
        axes[0].plot(d["E"], d["N"], label="ship")
        axes[0].set(xlabel="E (m)", ylabel="N (m)", aspect="equal",
                    title=f"K_p = {d['Kp']:.3g}, K_d = {d['Kd']:.3g}")
        axes[1].plot(d["t"][1:], d["y_e"])
        axes[1].set(xlabel="t (s)", ylabel="y_e (m)", title="cross-track error")

    sliders = {"T": _slider("T", 22.0, 5.0, 100.0, 1.0, "T (s)"),
               "K": _slider("K", 0.1, 0.02, 0.5, 0.01, "K (1/s)"),
               "zeta": _slider("zeta", 1.0, 0.5, 2.0, 0.05, "ζ"),
               "omega_b": _slider("omega_b", 0.3, 0.05, 1.0, 0.01, "ω_b (rad/s)"),
               "U": _slider("U", 5.0, 1.0, 15.0, 0.5, "U (m/s)"),
               "Delta": _slider("Delta", 100.0, 20.0, 500.0, 10.0, "Δ (m)")}
    return LoopExplorer(sliders, run, draw, "Ship: LOS guidance + PD autopilot")


# ------------------------------------------------------------------------------------------------
# UAV
# ------------------------------------------------------------------------------------------------

def uav_altitude_loop(steps=3000, h_d=150.0):
    """Sliders k1, k2, V_a on the UAV's backstepping altitude loop (exam 2b).

    Each move runs :func:`problem2.run_altitude_step` for ``steps`` steps (the trim at the new
    V_a, then the loop compiled once). Returns a :class:`LoopExplorer`.
    """
    from gnc_sym.derivations import problem2

    def run(v):
        out = problem2.run_altitude_step({"k1": v["k1"], "k2": v["k2"], "Va": v["Va"],
                                          "h_d": h_d}, steps=steps)
        res = out["result"]
        return {"t": res.t, "h": res["h"], "delta_e": out["u"][:, 0] if out["u"].ndim == 2
                else out["u"], "summary": out["summary"]}

    def draw(axes, d):
        axes[0].plot(d["t"], d["h"])
        axes[0].axhline(h_d, color="k", ls="--", lw=0.8)
        axes[0].set(xlabel="t (s)", ylabel="h (m)", title="altitude")
        n = min(len(d["t"]), len(d["delta_e"]))
        axes[1].plot(d["t"][:n], np.degrees(d["delta_e"][:n]))
        axes[1].set(xlabel="t (s)", ylabel="δ_e (deg)", title="elevator")

    sliders = {"k1": _slider("k1", 0.5, 0.05, 3.0, 0.05, "k1 (1/s)"),
               "k2": _slider("k2", 2.0, 0.1, 10.0, 0.1, "k2 (1/s)"),
               "Va": _slider("Va", 35.0, 20.0, 50.0, 1.0, "V_a (m/s)")}
    return LoopExplorer(sliders, run, draw, "UAV: backstepping altitude control")
