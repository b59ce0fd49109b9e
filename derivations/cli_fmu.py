"""``gnc-sym fmu TARGET --out FILE.fmu [--kind cs|me] [--set NAME=VALUE]... [--force] [--json]``.

Exports a target of :data:`gnc_sym.derivations.fmu_targets.TARGETS` as an FMI 2.0 FMU
(:func:`gnc_sym.fmu.export_fmu`). Every refusal comes before any work: an unknown target or kind,
a path whose folder does not exist, an existing file without ``--force``, an unknown parameter
or one outside its domain (one line, exit 2, nothing written). Thin on purpose: the heavy
modules are imported inside :func:`run`.
"""
from gnc_sym.cli import Command, parse_sets, print_json


def add_arguments(p):
    """Arguments of ``gnc-sym fmu``."""
    p.add_argument("target", help="ship-waypoints, ship-autopilot or uav-altitude")
    p.add_argument("--out", required=True, metavar="FILE.fmu", help="the FMU file to write")
    p.add_argument("--kind", default="cs", help="cs (Co-Simulation, default) or me (Model Exchange)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", default=[],
                   help="start value of a parameter (the scenario's --set names)")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    p.add_argument("--json", action="store_true", help="print what was written as one JSON object")


def run(args):
    """Check everything, build the target's system, write the FMU; prints its path (or JSON)."""
    from gnc_sym.errors import ParameterError
    from gnc_sym.fmu import check_kind, check_output_path, export_fmu
    from gnc_sym.derivations.fmu_targets import TARGETS, build

    if args.target not in TARGETS:
        raise ParameterError("target", f"must be one of {', '.join(sorted(TARGETS))}", args.target)
    check_kind(args.kind)
    check_output_path(args.out, args.force)
    sets = parse_sets(args.set)
    system = build(args.target, sets)      # names, domains and rules checked here
    system.check_rules()
    info = export_fmu(system, args.out, kind=args.kind, force=args.force)
    if args.json:
        print_json({"fmu": info})
    else:
        print(info["path"])
    return 0


COMMANDS = {"fmu": Command("export a model or closed loop as an FMI 2.0 FMU (co-simulation or "
                           "model exchange)", add_arguments, run)}
