"""``gnc-sym nomoto | manoeuvre | identify`` for a real ship (the Mariner-class vessel).

Thin on purpose (the CLI imports every ``cli_*`` module to build its parser): the work is in
:mod:`gnc_sym.derivations.mariner`, imported inside ``run``. Refusals (unknown vessel, bad
parameters, a plots folder that is not empty) are decided before any computation or write.

- ``gnc-sym nomoto --vessel mariner [--set U0=..] --json`` ->
  ``{"nomoto": {"K", "T1", "T2", "T3", "T", "A", "b", "published", ...}}``
- ``gnc-sym manoeuvre turning-circle|zigzag --vessel mariner [--set ...] [--plots DIR] --json``
  -> ``{"turning-circle": {...}}`` / ``{"zigzag": {...}}``
- ``gnc-sym identify nomoto --vessel mariner [--set ...] [--plots DIR] --json`` ->
  ``{"identify": {"K", "T", "offset_deg", "residual_deg", ...}}``
"""
from __future__ import annotations

from gnc_sym.cli import Command, parse_sets, print_json

VESSEL_NAMES = ("mariner",)


def _common(p, plots=True):
    p.add_argument("--vessel", default="mariner", help="the ship (known: mariner)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", default=[])
    p.add_argument("--json", action="store_true")
    if plots:
        p.add_argument("--plots", metavar="DIR", help="folder for the PNG figures")
        p.add_argument("--force", action="store_true", help="write into a non-empty folder")


def _prepare(args, kind, plots=True):
    """Check the vessel and the --set values, then prepare the plots folder: every refusal is
    decided before any computation or write. Returns (params, folder)."""
    from gnc_sym.derivations import mariner
    from gnc_sym.errors import ParameterError

    if args.vessel not in VESSEL_NAMES:
        raise ParameterError("vessel", f"must be one of: {', '.join(VESSEL_NAMES)}", args.vessel)
    sets = parse_sets(args.set)
    mariner.check_params(kind, sets)
    folder = None
    if plots and args.plots:
        from gnc_sym.io import prepare_out_dir

        folder = prepare_out_dir(args.plots, force=args.force)
    return sets, folder


def _emit(args, key, res, text):
    if args.json:
        print_json({key: res})
    else:
        print(text(res))


def _run_nomoto(args):
    sets, _ = _prepare(args, "nomoto", plots=False)
    from gnc_sym.derivations import mariner, mariner_report

    _emit(args, "nomoto", mariner.nomoto(sets), mariner_report.text_nomoto)
    return 0


def _run_manoeuvre(args):
    sets, folder = _prepare(args, args.kind)
    from gnc_sym.derivations import mariner, mariner_report

    if args.kind == "turning-circle":
        res = mariner.turning_circle(sets)
        text, plot = mariner_report.text_turning_circle, mariner_report.plot_turning_circle
    else:
        res = mariner.zigzag(sets)
        text, plot = mariner_report.text_zigzag, mariner_report.plot_zigzag
    if folder is not None:
        res["files"] = plot(res, folder)
    _emit(args, args.kind, res, text)
    return 0


def _run_identify(args):
    sets, folder = _prepare(args, "identify")
    from gnc_sym.derivations import mariner, mariner_report

    res = mariner.identify(sets)
    if folder is not None:
        res["files"] = mariner_report.plot_identification(res, folder)
    _emit(args, "identify", res, mariner_report.text_identify)
    return 0


def _args_nomoto(p):
    _common(p, plots=False)


def _args_manoeuvre(p):
    p.add_argument("kind", choices=("turning-circle", "zigzag"))
    _common(p)


def _args_identify(p):
    p.add_argument("model", choices=("nomoto",))
    _common(p)


COMMANDS = {
    "nomoto": Command("Nomoto model of a real ship derived from its nonlinear model",
                      _args_nomoto, _run_nomoto),
    "manoeuvre": Command("IMO standard manoeuvres (turning circle, zig-zag) in generated C",
                         _args_manoeuvre, _run_manoeuvre),
    "identify": Command("identify a Nomoto model from simulated zig-zag trials",
                        _args_identify, _run_identify),
}
