"""``gnc-sym montecarlo SCENARIO --runs N [--seed S] [--set NAME=LO:HI]... [--scheduler ADDR |
--workers K] [--chunk C] [--json] [--out FILE.csv]`` (issue 13; thin: the work is imported in run).

The scenarios are the ``SWEEPS`` registries of the ``derivations/sweep_*.py`` modules
(:mod:`gnc_sym.derivations.sweep_scenarios`: ``uav-altitude``, ``ship-waypoints``). ``--set
NAME=LO:HI`` draws that parameter uniformly in [LO, HI] (replacing the scenario's default range),
``--set NAME=VALUE`` holds it at VALUE. ``--scheduler tcp://host:port`` runs the chunks on an
existing Dask scheduler, ``--workers K`` on a LocalCluster of K processes, neither in this
process (OpenMP). ``--grid NAME=V1,V2,...`` sweeps NAME over those values (every combination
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
    p.add_argument("--timeout", type=float, default=5.0, metavar="S",
                   help="seconds to reach the scheduler and see a worker (default 5)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", metavar="FILE.csv", help="one row per run: parameters and metrics")
    p.add_argument("--force", action="store_true", help="overwrite --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _positive_int(name, value):
    from gnc_sym.errors import ParameterError

    if value is not None and value < 1:
        raise ParameterError(name, "must be an integer >= 1", value)


def _run(args):
    import os

    from gnc_sym import progress, sweep
    from gnc_sym.errors import ParameterError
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
    if not args.timeout > 0:
        raise ParameterError("timeout", "must be > 0", args.timeout)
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
        try:
            grid[name] = [float(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise ParameterError(name, "--grid needs NAME=V1,V2,... (numbers)", text) from None
        if not _ or not grid[name]:
            raise ParameterError(item, "--grid needs NAME=V1,V2,... (numbers)")
    problem = registry[args.scenario](steps=args.steps)
    sweep.make_plan(problem, args.runs, args.seed, vary, grid)    # names, ranges, domains

    with conn as (client, backend, n_workers):
        res = sweep.sweep(problem, args.runs, seed=args.seed, vary=vary, grid=grid,
                          client=client,
                          chunk=args.chunk, backend=backend, workers=n_workers,
                          desc=f"montecarlo {args.scenario}")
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
