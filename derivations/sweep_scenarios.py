"""Monte-Carlo studies of the closed loops (``gnc-sym montecarlo``) and the Dask benchmark.

``SWEEPS = {name: factory}``: ``factory(steps=None) -> gnc_sym.sweep.SweepProblem``. The CLI merges
the ``SWEEPS`` of every ``derivations/sweep_*.py`` module, so a new study (e.g.
``mariner-waypoints``) is a module ``sweep_<topic>.py`` with its own ``SWEEPS``, no edit here.

- ``uav-altitude``: exam 2f (:func:`gnc_sym.derivations.problem2.sweep_problem`): the
  backstepping altitude loop on the full Aerosonde model, the controller's internal model
  perturbed ±20 %; metrics |h(T) − h_d|, h(T) − h_d, |V_a(T) − V_ref|.
- ``ship-waypoints``: the DESIGN.md ``ship-waypoints`` mission (Nomoto ship, lookahead LOS, PD
  with the 1f gains designed for the nominal T, K), the true ship's T and K ±20 %; metrics, kept
  by running accumulators in the compiled step: the largest cross-track error to starboard
  and to port (the overshoot past each new leg), the final |y_e| and the waypoint switches.

``SCENARIOS["montecarlo-dask"]`` is ``gnc-sym bench --scenario montecarlo-dask``: 20 000 UAV runs on
a LocalCluster of 2 worker processes against 1, the task overhead at the default chunk size,
and a bitwise identity check against the in-process run.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["SWEEPS", "SCENARIOS", "uav_altitude", "ship_waypoints", "bench_dask"]

#: Spread of the ship's true T and K about the design values in ``ship-waypoints``.
SHIP_SPREAD = 0.20


def uav_altitude(steps=None):
    """Exam 2f's Monte Carlo as a sweep problem (see :func:`problem2.sweep_problem`)."""
    from gnc_sym.derivations import problem2

    return problem2.sweep_problem(steps=steps)


def ship_waypoints(steps=None):
    """The ``ship-waypoints`` mission as a sweep problem: true T, K drawn ±SHIP_SPREAD about the
    design values (the PD gains stay those designed for the nominal ship, exam 1f).

    z = [N, E, ψ, r, k, max y_e, max(−y_e), switches]; y_e is the cross-track error (positive
    to starboard, [F21] eq. 12.55) of the state after each step from its active segment, a switch
    is k⁺ ≠ k. Metrics: ``y_e_starboard_max`` (m; on this square the switch leaves the ship
    about R to starboard of the new leg, so this is ≈ R in every run), ``y_e_port_max`` (m; the
    overshoot past each new leg, the worst run's), ``cross_track_final`` |y_e(T)| (m),
    ``waypoints_reached`` (switches).
    """
    import casadi as ca

    from gnc_sym.derivations import ship_scenarios as ss
    from gnc_sym.guidance import WaypointManager, path_errors
    from gnc_sym.io import resolve_params
    from gnc_sym.sweep import SweepProblem, Uniform

    P = resolve_params(ss.PARAMS, None)
    _wn, Kp, Kd = ss.pd_gains(P["T"], P["K"], P["zeta"], P["omega_b"])
    P.update(Kp=Kp, Kd=Kd, delta_max=math.radians(P["delta_max_deg"]))
    wpm = WaypointManager(ss.WAYPOINTS, P["R"], cyclic=True, name="R")
    named = ss.closed_loop_step(wpm, P["h"])   # the loop composed by name, parameters named

    def y_e(x):                                 # cross-track error from the active segment
        a, b = wpm.segment(x["waypoint"])
        return path_errors(x["N"], x["E"], a, b)[1]

    accumulate = {"y_e_starboard_max": ("max", lambda x, xn, p: y_e(xn)),
                  "y_e_port_max": ("max", lambda x, xn, p: -y_e(xn)),
                  "switches": ("sum", lambda x, xn, p: xn["waypoint"] != x["waypoint"])}

    def metrics(z, p):
        return {"y_e_starboard_max": z["y_e_starboard_max"], "y_e_port_max": z["y_e_port_max"],
                "cross_track_final": ca.fabs(y_e(z)), "waypoints_reached": z["switches"]}

    N0, E0 = wpm.waypoints[0]
    x0 = {"N": N0, "E": E0, "psi": 0.0, "r": 0.0, "waypoint": 1.0}
    N = int(steps) if steps else ss.DEFAULT_STEPS
    s = SHIP_SPREAD
    vary = {n: Uniform(*sorted((P[n] * (1 - s), P[n] * (1 + s)))) for n in ("T", "K")}
    return SweepProblem(name="ship_waypoints", step=named, x0=x0, N=N,
                        params={n: float(P[n]) for n in named.param_names},
                        metrics=metrics, accumulate=accumulate, vary=vary, worst="y_e_port_max",
                        units={"y_e_starboard_max": "m", "y_e_port_max": "m",
                               "cross_track_final": "m", "waypoints_reached": ""})


SWEEPS = {"uav-altitude": uav_altitude, "ship-waypoints": ship_waypoints}


# ------------------------------------------------------------------------------------ bench
BENCH_RUNS = 20_000


def _identical(a, b):
    """Bitwise equality of two sweeps' parameters and metrics (NaN where NaN)."""
    for d1, d2 in ((a.params, b.params), (a.metrics, b.metrics)):
        if d1.keys() != d2.keys():
            return False
        for n in d1:
            if d1[n].tobytes() != d2[n].tobytes():
                return False
    return a.failures == b.failures


def bench_dask(steps=None, runs=None):
    """``bench --scenario montecarlo-dask``: 2 LocalCluster workers against 1 on the 2f study.

    Measures (one repetition each): the in-process run on one OpenMP thread (the reference for
    the bitwise check and the cost per run-step), a LocalCluster of 1 and of 2 worker processes
    (one thread each) at the default chunk size. Beside the wall times, each chunk's own wall and
    CPU seconds (measured in the task, where it ran) give the task overhead, the share of the
    workers' time spent outside the chunks, ``1 - Σ task / (workers · wall)``, and the cores the
    sweep really got, ``Σ task CPU / wall`` (on a shared machine below the worker count: then
    the speedup is bounded by the machine, not by the code). ``steps`` shortens the horizon.
    """
    import os

    from gnc_sym.errors import DesignError
    from gnc_sym.sweep import connect, sweep

    prob = uav_altitude(steps=steps)
    runs = int(runs or BENCH_RUNS)
    seed = 1
    load0 = os.getloadavg()[0]
    sweep(prob, 4, seed=seed, progress=False)       # compile (cached)
    local1 = sweep(prob, runs, seed=seed, threads=1, progress=False)
    results = {}
    for k in (1, 2):
        with connect(workers=k) as (client, backend, n):
            sweep(prob, 2 * k, seed=seed, client=client, chunk=1, progress=False)  # warm workers
            results[k] = sweep(prob, runs, seed=seed, client=client, backend=backend, workers=n,
                               progress=False)
    for k, r in results.items():
        if not _identical(r, local1):
            raise DesignError(f"montecarlo-dask: {k} worker(s) and the local run differ")
    run_steps = runs * prob.N

    def record(r, k):
        return {"wall_time_s": r.wall_time_s, "task_s": r.task_s, "task_cpu_s": r.task_cpu_s,
                "chunk": r.chunk, "tasks": math.ceil(runs / r.chunk),
                "task_overhead_fraction": 1.0 - r.task_s / (k * r.wall_time_s),
                "cores_used": r.task_cpu_s / r.wall_time_s}

    d1, d2 = record(results[1], 1), record(results[2], 2)
    # the contract's like-for-like single-thread figures: the sweep's C beside the VM and numpy
    # loop of the same closed loop (uav-altitude's bench, a few hundred steps of each)
    from gnc_sym.derivations import problem2

    base = problem2.SCENARIOS["uav-altitude"].bench(steps=prob.N)
    return {"steps": prob.N, "dt": prob.dt, "runs": runs, "final_state": base["final_state"],
            "h_error_abs_max": float(np.nanmax(local1.metrics["h_error_abs"])),
            "ns_per_step": {"generated_c": local1.wall_time_s / run_steps * 1e9,
                            "casadi_vm": base["ns_per_step"]["casadi_vm"],
                            "numpy_loop": base["ns_per_step"]["numpy_loop"]},
            "cpu_ns_per_run_step": local1.task_cpu_s / run_steps * 1e9,
            "local_1_thread": record(local1, 1), "dask_1_worker": d1, "dask_2_workers": d2,
            "speedup_2_vs_1_worker": d1["wall_time_s"] / d2["wall_time_s"],
            "task_overhead_fraction": d1["task_overhead_fraction"],
            "load_average_1min": [load0, os.getloadavg()[0]],
            "bitwise_identical": True}


class _DaskBench:
    """``montecarlo-dask``: only a benchmark (``gnc-sym montecarlo`` is the study itself)."""

    def simulate(self, steps=None, out=None, plots=None, force=False, params=None):
        from gnc_sym.errors import ParameterError

        raise ParameterError("scenario", "montecarlo-dask is a benchmark: run `gnc-sym bench "
                             "--scenario montecarlo-dask` or `gnc-sym montecarlo uav-altitude`")

    def bench(self, steps=None):
        return bench_dask(steps=steps)


SCENARIOS = {"montecarlo-dask": _DaskBench()}
