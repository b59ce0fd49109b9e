"""``fmu-ship``: the ship-waypoints loop run as its Co-Simulation FMU, timed beside gnc_sym's run.

``bench`` (``gnc-sym bench --scenario fmu-ship``) exports the ``ship-waypoints`` FMU
(:func:`gnc_sym.derivations.fmu_targets.ship_waypoints`, compiled once and cached), runs N steps
of h = 0.1 s as one ``fmi2DoStep`` of N h (the FMU's own RK4 loop, called through fmpy) and the
same N steps through :func:`gnc_sym.simulate.simulate`'s compiled run, checks that the final
states agree to 1e-9 and reports the cost per step of both and their ratio (the issue's target:
the FMU within 2x). It also reports what one ``fmi2DoStep`` of a single h costs when called from
Python (ctypes and fmpy's checks dominate that number), and the contract's
``ns_per_step`` (generated C, CasADi VM, numpy loop) of the same loop.

``simulate`` runs the FMU with fmpy (Co-Simulation, start values by the scenario's ``--set``
names) and writes its trajectory as CSV.
"""
from __future__ import annotations

import math
import os
import tempfile
import time
from types import SimpleNamespace

import numpy as np

__all__ = ["SCENARIOS", "bench", "simulate"]

BENCH_STEPS = 200_000
CALL_STEPS = 2_000
NUMPY_STEPS = 20_000


def _export(tmp, params=None):
    from gnc_sym.derivations import fmu_targets as ft
    from gnc_sym.fmu import export_fmu

    path = os.path.join(tmp, "ship_waypoints.fmu")
    export_fmu(ft.ship_waypoints(params), path, kind="cs")
    return path


def _slave(path, tag):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(path)
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=tag)
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    return f, {v.name: v.valueReference for v in md.modelVariables}


def bench(steps=None):
    """FMU step cost against gnc_sym's compiled run of the same loop (see the module text).

    Returns
    -------
    dict
        The bench contract (``steps``, ``dt``, ``final_state``, ``ns_per_step`` with
        ``generated_c``, ``casadi_vm``, ``numpy_loop``) plus ``fmu_ns_per_step`` (one doStep of
        N h), ``ratio_fmu_vs_generated_c``, ``fmu_call_ns`` (one doStep of h from Python) and
        ``max_final_difference``.
    """
    from gnc_sym import simulate as sim
    from gnc_sym.derivations import ship_scenarios as sc
    from gnc_sym.errors import GncError, ParameterError
    from gnc_sym.guidance import WaypointManager
    from gnc_sym.kinematics import ssa

    if steps is None:
        steps = BENCH_STEPS
    if isinstance(steps, bool) or int(steps) != steps or steps < 1:
        raise ParameterError("steps", "must be an integer >= 1", steps)
    steps = int(steps)
    v = {k: d[0] for k, d in sc.PARAMS.items()}
    h = v["h"]
    _wn, Kp, Kd = sc.pd_gains(v["T"], v["K"], v["zeta"], v["omega_b"])
    p = dict(v, Kp=Kp, Kd=Kd, delta_max=math.radians(v["delta_max_deg"]))
    step = sc.closed_loop_step(WaypointManager(sc.WAYPOINTS, v["R"], cyclic=True, name="R"), h)
    x0 = dict(zip(sc.STATE_NAMES, (0.0, 0.0, 0.0, 0.0, 1.0)))
    pv = {n: p[n] for n in step.param_names}
    sim.simulate(step, x0, steps, params=pv)                     # build and compile
    t_c, res = math.inf, None
    for _ in range(3):
        t0 = time.perf_counter()
        res = sim.simulate(step, x0, steps, params=pv)
        t_c = min(t_c, time.perf_counter() - t0)
    with tempfile.TemporaryDirectory(prefix="gnc_sym_fmu_bench_") as tmp:
        path = _export(tmp)
        t_f, final = math.inf, None
        for i in range(3):
            f, vr = _slave(path, f"bench{i}")
            t0 = time.perf_counter()
            f.doStep(currentCommunicationPoint=0.0, communicationStepSize=steps * h)
            t_f = min(t_f, time.perf_counter() - t0)
            final = dict(zip(("N", "E", "psi", "r", "waypoint"),
                             f.getReal([vr[n] for n in ("N", "E", "psi", "r", "waypoint")])))
            f.terminate()
            f.freeInstance()
        f, vr = _slave(path, "calls")
        n_calls = min(steps, CALL_STEPS)
        t0 = time.perf_counter()
        for k in range(n_calls):
            f.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
        t_call = (time.perf_counter() - t0) / n_calls
        f.terminate()
        f.freeInstance()
    diff = max(abs(final[n] - res[n][-1]) for n in ("N", "E", "psi", "r"))
    if not diff <= 1e-9 * max(1.0, np.abs(res.x[:, :2]).max()):
        raise GncError(f"bench fmu-ship: the FMU and gnc_sym disagree (final difference {diff:.3g})")
    n_vm = min(steps, NUMPY_STEPS)
    t0 = time.perf_counter()
    rv = sim.simulate(step, x0, n_vm, params=pv, backend="vm")
    t_vm = time.perf_counter() - t0
    n_np = min(steps, NUMPY_STEPS)
    t0 = time.perf_counter()
    X_np, _D = sc.numpy_loop(n_np)
    t_np = time.perf_counter() - t0
    if not (np.allclose(rv.x, res.x[: n_vm + 1], rtol=1e-8, atol=1e-6)
            and np.allclose(X_np, res.x[: n_np + 1], rtol=1e-8, atol=1e-6)):
        raise GncError("bench fmu-ship: the CasADi VM or the numpy loop disagrees with the C run")
    ns_c = 1e9 * t_c / steps
    ns_f = 1e9 * t_f / steps
    final["psi"] = float(ssa(final["psi"]))
    final["waypoint"] = int(round(final["waypoint"]))
    return {"steps": steps, "dt": h, "final_state": final,
            "ns_per_step": {"generated_c": ns_c, "casadi_vm": 1e9 * t_vm / n_vm,
                            "numpy_loop": 1e9 * t_np / n_np},
            "fmu_ns_per_step": ns_f, "ratio_fmu_vs_generated_c": ns_f / ns_c,
            "fmu_call_ns": 1e9 * t_call, "max_final_difference": diff}


def simulate(steps=None, out=None, plots=None, force=False, params=None):
    """Run the ship-waypoints FMU with fmpy (Co-Simulation); CSV of t, N, E, psi, r, waypoint, delta.

    ``params``: start values by the scenario's names (checked before any work); ``plots`` is not
    offered by this scenario (refused).
    """
    import fmpy

    from gnc_sym.derivations import fmu_targets as ft
    from gnc_sym.derivations import ship_scenarios as sc
    from gnc_sym.errors import ParameterError
    from gnc_sym.io import refuse_existing_file, resolve_params
    from gnc_sym.kinematics import ssa

    steps = 20000 if steps is None else steps
    if isinstance(steps, bool) or int(steps) != steps or steps < 1:
        raise ParameterError("steps", "must be an integer >= 1", steps)
    if plots is not None:
        raise ParameterError("plots", "fmu-ship draws no figures (use ship-waypoints)", plots)
    P = resolve_params(sc.PARAMS, params)
    ft.ship_waypoints(params).check_rules()
    if out is not None:
        refuse_existing_file(out, force)
    with tempfile.TemporaryDirectory(prefix="gnc_sym_fmu_sim_") as tmp:
        path = _export(tmp, params)
        res = fmpy.simulate_fmu(path, stop_time=int(steps) * P["h"], output_interval=P["h"])
    names = ["N", "E", "psi", "r", "waypoint", "delta"]
    if out is not None:
        tmp_out = f"{out}.tmp{os.getpid()}"
        np.savetxt(tmp_out, np.column_stack([res["time"]] + [res[n] for n in names]),
                   delimiter=",", fmt="%.17g", header=",".join(["t"] + names), comments="")
        os.replace(tmp_out, out)
    last = res[-1]
    return {"steps": int(steps), "dt": P["h"], "backend": "fmu (fmpy, co-simulation)",
            "final_state": {"N": float(last["N"]), "E": float(last["E"]),
                            "psi": float(ssa(last["psi"])),
                            "r": float(last["r"]), "waypoint": int(round(last["waypoint"]))},
            "files": [str(out)] if out is not None else []}


SCENARIOS = {"fmu-ship": SimpleNamespace(simulate=simulate, bench=bench, params=None,
                                         doc=__doc__.splitlines()[0])}
