"""``gnc-sym montecarlo SCENARIO --runs N [--seed S] [--set NAME=LO:HI]... [--scheduler ADDR |
--workers K] [--chunk C] [--json] [--out FILE.csv]`` (issue 13; thin: the work is imported in run).

The scenarios are the ``SWEEPS`` registries of the ``derivations/sweep_*.py`` modules
(:mod:`gnc_sym.derivations.sweep_scenarios`: ``uav-altitude``, ``ship-waypoints``). ``--set
NAME=LO:HI`` draws that parameter uniformly in [LO, HI] (replacing the scenario's default range),
``--set NAME=VALUE`` holds it at VALUE. ``--scheduler tcp://host:port`` runs the chunks on an
existing Dask scheduler, ``--workers K`` on a LocalCluster of K processes, neither in this
process (OpenMP). A lost scheduler or lost workers stop the run with one line saying what was
lost and how many runs had finished; with ``--out FILE.csv`` the finished runs are written to
``FILE.partial.csv`` (atomically; the others marked "not run"). Before any run, the stored
results are checked against the memory budget and the estimated time against the time limit
by the engine's :func:`gnc_sym.sweep.check_size` (first on a static estimate, then on one run
timed on the built artefact, :func:`gnc_sym.sweep.calibrate_run_s`); ``--force-large`` lifts
the time limit only. ``--grid NAME=V1,V2,...`` sweeps NAME over those values (every combination
of the grid parameters, ``--runs`` runs at each point). Same seed, same per-run numbers,
whatever the backend and the chunking.
"""
from __future__ import annotations

import gnc_sym.cli as cli

#: Prefix of the derivations modules whose ``SWEEPS`` dicts make the scenario registry.
SWEEP_MODULE_PREFIX = "sweep_"


def sweeps() -> dict:
    """The Monte-Carlo scenario registry: ``SWEEPS`` of every ``derivations/sweep_*.py`` merged,
    ``{name: factory(steps=None) -> gnc_sym.sweep.SweepProblem}``."""
    import importlib
    import pkgutil

    import gnc_sym.derivations as d

    out = {}
    for info in sorted(pkgutil.iter_modules(d.__path__), key=lambda i: i.name):
        if info.name.startswith(SWEEP_MODULE_PREFIX):
            mod = importlib.import_module(f"gnc_sym.derivations.{info.name}")
            out.update(getattr(mod, "SWEEPS", {}) or {})
    return out


def _add_arguments(p):
    p.add_argument("scenario", help="Monte-Carlo scenario (uav-altitude, ship-waypoints, ...)")
    p.add_argument("--runs", type=int, required=True, metavar="N", help="number of runs (>= 1)")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="seed; run j draws from Philox(key=(j, S)) (default 0)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=LO:HI",
                   help="draw NAME uniformly in [LO, HI] (or hold it: NAME=VALUE)")
    p.add_argument("--grid", action="append", default=[], metavar="NAME=V1,V2,...",
                   help="sweep NAME over these values (every combination of the --grid "
                        "parameters, --runs runs at each point)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="existing Dask scheduler, e.g. tcp://host:8786")
    where.add_argument("--workers", type=int, metavar="K",
                       help="start a Dask LocalCluster of K worker processes")
    p.add_argument("--chunk", type=int, metavar="C", help="runs per task (default: tasks of ~1 s, "
                   "at least 4 per worker, at most 1000 runs); does not change the results")
    p.add_argument("--steps", type=int, metavar="N", help="steps per run (default: the scenario's)")
    p.add_argument("--timeout", default="5", metavar="S",
                   help="seconds to reach the scheduler and see a worker (default 5, at most "
                        "3600)")
    p.add_argument("--force-large", action="store_true",
                   help="run even when the estimated time exceeds the limit (never the memory "
                        "limit)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", metavar="FILE.csv", help="one row per run: parameters and metrics")
    p.add_argument("--force", action="store_true", help="overwrite --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _positive_int(name, value):
    from gnc_sym.errors import ParameterError

    if value is not None and value < 1:
        raise ParameterError(name, "must be an integer >= 1", value)


#: Largest --timeout (s): beyond an hour a missing scheduler is not worth waiting for.
TIMEOUT_MAX_S = 3600.0
#: Memory one Dask worker process takes (CasADi, numpy, the compiled artefact), for the check of
#: --workers against the memory budget.
WORKER_BYTES = 250 * 2 ** 20


def _timeout(text):
    """``--timeout`` as a finite number of seconds in (0, TIMEOUT_MAX_S]."""
    import math

    from gnc_sym.errors import ParameterError

    try:
        v = float(text)
    except (TypeError, ValueError):
        raise ParameterError("timeout", "must be a number of seconds", text) from None
    if not (math.isfinite(v) and 0 < v <= TIMEOUT_MAX_S):
        raise ParameterError("timeout", f"must be a finite number of seconds in (0, "
                                        f"{TIMEOUT_MAX_S:g}]", text)
    return v


def _check_workers(workers):
    """``--workers``: at most 4 processes per core, and their memory within the budget."""
    import os

    from gnc_sym.errors import ParameterError
    from gnc_sym.io import check_work

    if workers is None:
        return
    cap = 4 * (os.cpu_count() or 1)
    if workers > cap:
        raise ParameterError("workers", f"must be <= {cap} on this machine (4 worker processes "
                                        f"per core; it has {os.cpu_count() or 1})", workers)
    check_work("workers", f"{workers} worker processes", nbytes=workers * WORKER_BYTES)


def partial_path(out):
    """Where the finished runs of a stopped sweep go: ``FILE.partial.csv`` beside ``--out``
    (never ``--out`` itself, which would then look complete)."""
    from pathlib import Path

    p = Path(out)
    return p.with_name(p.stem + ".partial" + (p.suffix or ".csv"))


def _save_partial(e, args):
    """Write the finished runs of a stopped sweep (only when --out asked for a table),
    atomically, marked partial by name and by the "not run" failures; the sentence to add."""
    if args.out is None or e.partial is None or e.done == 0:
        return ""
    path = partial_path(args.out)
    try:
        e.partial.to_csv(path, force=args.force)
    except Exception as w:                                # noqa: BLE001 - report, don't mask
        return f" (the partial table could not be written: {w})"
    return f"; the {e.done} finished runs are in {path} (partial)"


def _run(args):
    import os

    from gnc_sym import progress, sweep
    from gnc_sym.errors import GncError, ParameterError
    from gnc_sym.io import refuse_existing_file, to_jsonable

    if args.quiet:
        progress.set_quiet(True)
    # every refusal first: numbers, scenario, output file, Dask, parameter names and ranges
    _positive_int("runs", args.runs)
    _positive_int("chunk", args.chunk)
    _positive_int("workers", args.workers)
    _positive_int("steps", args.steps)
    if args.seed < 0:
        raise ParameterError("seed", "must be an integer >= 0", args.seed)
    args.timeout = _timeout(args.timeout)
    _check_workers(args.workers)
    registry = sweeps()
    if args.scenario not in registry:
        raise ParameterError("scenario", f"must be one of {', '.join(sorted(registry))}",
                             args.scenario)
    if args.out is not None:
        refuse_existing_file(args.out, force=args.force)
        folder = os.path.dirname(os.path.abspath(args.out))
        if not os.path.isdir(folder):
            raise ParameterError("out", "its folder does not exist", args.out)
    conn = sweep.connect(scheduler=args.scheduler, workers=args.workers, timeout=args.timeout)
    vary = {}
    for item in args.set:
        if "=" not in item:
            raise ParameterError(item, "must be given as NAME=LO:HI or NAME=VALUE")
        name, text = item.split("=", 1)
        vary[name.strip()] = sweep.parse_range(name.strip(), text)
    grid = {}
    for item in args.grid:
        name, _, text = item.partition("=")
        name = name.strip()
        if not _ or not name:
            raise ParameterError(item, "--grid needs NAME=V1,V2,... (numbers)")
        items = text.split(",")
        if any(not v.strip() for v in items):
            raise ParameterError(name, "--grid has an empty value (write NAME=V1,V2,...)", text)
        try:
            grid[name] = [float(v) for v in items]
        except ValueError:
            raise ParameterError(name, "--grid needs NAME=V1,V2,... (numbers)", text) from None
        if not grid[name]:
            raise ParameterError(item, "--grid needs NAME=V1,V2,... (numbers)")
    problem = registry[args.scenario](steps=args.steps)
    plan, total = sweep.make_plan(problem, args.runs, args.seed, vary, grid)  # names, ranges
    local_workers = args.workers or (os.cpu_count() or 1)
    if args.scheduler is None:      # the engine's own check, before connecting (static estimate)
        sweep.check_size(problem, plan, total, local_workers, args.force_large)

    try:
        with conn as (client, backend, n_workers):
            # sweep() checks again on the time of one run measured on the built artefact
            res = sweep.sweep(problem, args.runs, seed=args.seed, vary=vary, grid=grid,
                              client=client, force_large=args.force_large,
                              chunk=args.chunk, backend=backend, workers=n_workers,
                              desc=f"montecarlo {args.scenario}")
    except sweep.DistributedFailure as e:
        raise GncError(str(e) + _save_partial(e, args)) from None
    if args.out is not None:
        res.to_csv(args.out, force=args.force)
    summary = res.summary()
    if args.json:
        cli.print_json({"montecarlo": summary})
        return 0
    s = to_jsonable(summary)
    print(f"{args.scenario}: {s['runs']} runs, seed {s['seed']}, backend {s['backend']} "
          f"({s['workers']} worker(s), chunks of {res.chunk}), {s['wall_time_s']:.3g} s, "
          f"{s['failed']} failed")
    for name, st in s["metrics"].items():
        unit = problem.units.get(name, "")
        print(f"  {name}{f' ({unit})' if unit else ''}: " + ", ".join(
            f"{k} {v:.6g}" if isinstance(v, float) else f"{k} {v}" for k, v in st.items()))
    w = s["worst"]
    if w["run"] is not None:
        print(f"  worst run {w['run']} ({w['metric']} = {w['value']:.6g}): " + ", ".join(
            f"{k} = {v:.6g}" for k, v in w["params"].items()))
    for j, why in list(res.failures.items())[:10]:
        print(f"  run {j} failed: {why}")
    if len(res.failures) > 10:
        print(f"  ... and {len(res.failures) - 10} more failed runs (see --out)")
    if args.out is not None:
        print(f"  per-run table written to {args.out}")
    return 0


COMMANDS = {"montecarlo": cli.Command(
    "Monte Carlo / parameter sweep of a closed loop, locally (OpenMP) or on Dask",
    _add_arguments, _run)}
