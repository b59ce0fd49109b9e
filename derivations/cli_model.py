"""``gnc-sym model list|show``, ``gnc-sym linearise`` and ``gnc-sym check``: derive and check from the
command line.

- ``model list [--json]``: every registered model (:mod:`gnc_sym.models.registry`) with its states,
  inputs, outputs, parameters (units, defaults, domains) and trim.
- ``model show NAME [--latex] [--json] [--set P=V]...``: the equations, from the SymPy view of the
  CasADi model (:meth:`gnc_sym.model.Model.to_sympy`).
- ``linearise NAME [--trim] [--at N=V]... [--set P=V]... [--states a,b] [--inputs c,d] [--symbolic]
  [--transfer-functions] [--json | --latex]``: exact Jacobians at a named operating point or the model's trim
  (:mod:`gnc_sym.checking`, :mod:`gnc_sym.trim`). JSON: ``{"linearise": {"model", "states",
  "inputs", "outputs", "x0", "u0", "params", "A", "B", "C", "D", "poles"}}``; with
  ``--transfer-functions`` (a fixed-wing model) also ``"transfer_functions": {"trim",
  "coefficients": {a_phi1 ...: {"book", "linearisation", "difference", "book_is_exact"}},
  "explained", "transfer_functions"}`` (:func:`gnc_sym.fixedwing.transfer_function_coefficients`).
- ``check NAME [--A M] [--B M] [--C M] [--D M] ...``: a hand-worked linearisation compared entry by
  entry (:func:`gnc_sym.checking.check_linearisation`). JSON: ``{"check": {"equal", "entries",
  "counterexample", "verdict", "max_rel_gap", "points", "rtol", "atol"}}``: ``verdict`` is
  "identical" (SymPy equivalence), "within_tolerance" (equal within rtol/atol at the points
  tried, largest relative gap ``max_rel_gap``) or "different". Exit 0 whether equal or not; 2 for input that does not parse or fit.

Thin on purpose: the registry, SymPy and CasADi are imported inside ``run``.
"""
from __future__ import annotations

from gnc_sym.cli import Command, parse_sets, print_json
from gnc_sym.errors import ParameterError

_RTOL, _ATOL = 1e-6, 1e-9

# loop parameters of problem 2's closed loop: unit, domain, doc
_UAV_LOOP_P = {
    "k1": ("1/s", "positive", "backstepping gain of z1 = h - h_ref"),
    "k2": ("1/s", "positive", "backstepping gain of z2 = -w - alpha1"),
    "h_d": ("m", "positive", "desired altitude"),
    "V_ref": ("m/s", "positive", "airspeed reference of the throttle PI"),
    "delta_t0": ("", "real", "throttle feed-forward (the trim throttle at V_ref)"),
    "kV_p": ("1/(m/s)", "real", "throttle PI proportional gain"),
    "kV_i": ("1/m", "real", "throttle PI integral gain"),
    "hdot_max": ("m/s", "positive", "reference-filter climb-rate limit"),
    "k_ref": ("1/s", "positive", "reference-filter gain"),
    "k_phi": ("rad/rad", "real", "roll hold gain"),
    "k_p": ("rad/(rad/s)", "real", "roll-rate damping gain"),
    "k_r": ("rad/(rad/s)", "real", "yaw damper gain"),
    "delta_e_max": ("rad", "positive", "elevator limit"),
}


def uav_altitude_loop():
    """The ``uav-altitude`` scenario's nominal closed loop as a :class:`gnc_sym.model.Model`.

    States: the 12 UAV states, the throttle PI integral ``xi_V`` (m) and the filtered reference
    ``h_ref`` (m); no inputs; parameters: the Aerosonde figures (plant and controller's internal
    model are the same: the nominal loop) and the loop settings of problem 2
    (:func:`gnc_sym.derivations.problem2.closed_loop`: backstepping elevator law of 2b, throttle
    PI, wings-level hold, rate-limited reference). Outputs: the commands and the airspeed.
    """
    import casadi as ca

    from gnc_sym.derivations import problem2 as p2
    from gnc_sym.model import Model
    from gnc_sym.models import uav

    cl = p2.closed_loop()
    plant = uav.uav_model()
    Va0 = p2.PARAMS["Va"][0]
    tr = uav.trim(Va0, model=plant, h=p2.LOOP["h0"])
    defaults = {"k1": p2.PARAMS["k1"][0], "k2": p2.PARAMS["k2"][0], "h_d": p2.PARAMS["h_d"][0],
                "V_ref": Va0, "delta_t0": tr.delta_t}
    defaults.update({k: p2.LOOP[k] for k in p2.LOOP_P if k in p2.LOOP})
    m = Model("uav_altitude_loop", description="Aerosonde + backstepping altitude loop (exam 2b)")
    X = [m.state(v.name, unit=v.unit, doc=v.doc) for v in plant.states]
    X += [m.state("xi_V", unit="m", doc="throttle PI integral of V_ref - V_a"),
          m.state("h_ref", unit="m", doc="rate-limited altitude reference")]
    P = [m.param(v.name, v.default, unit=v.unit, domain=v.domain, doc=v.doc)
         for v in plant.params]
    L = [m.param(n, defaults[n], unit=_UAV_LOOP_P[n][0], domain=_UAV_LOOP_P[n][1],
                 doc=_UAV_LOOP_P[n][2]) for n in p2.LOOP_P]
    x, pp = ca.vertcat(*X), ca.vertcat(*P)
    PP = ca.vertcat(pp, pp, *L)
    xdot = cl["rhs"](x, PP)
    m.set_dynamics({n: xdot[i] for i, n in enumerate(m.state_names)})
    u, _raw = cl["control"](x, PP)
    for i, n in enumerate(plant.input_names):
        m.output(n, u[i], unit=plant.var(n).unit)
    return m


def _uav_loop_guess(p):
    """Starting guess of the loop's trim: the plant's level trim at V_ref, at h = h_ref = h_d."""
    from gnc_sym.models import uav

    plant = uav.uav_model()
    tr = uav.trim(p["V_ref"], model=plant, p={k: p[k] for k in plant.param_names})
    return {"u": tr.x[3], "w": tr.x[5], "theta": tr.alpha, "h": p["h_d"], "h_ref": p["h_d"],
            "xi_V": 0.0}


def _registry():
    """The model registry, with the closed loops that derivations build (registered once)."""
    from gnc_sym.models import registry

    if "uav-altitude-loop" not in registry.names():
        registry.register(
            "uav-altitude-loop", uav_altitude_loop,
            "closed loop: Aerosonde + backstepping altitude law, throttle PI, wings-level hold",
            "exam P2 2b-2f; derivations/problem2.py closed_loop(); scenario uav-altitude",
            registry.TrimSpec("level flight at h = h_ref = h_d, V_a = V_ref: u, w, theta, h, "
                              "xi_V, h_ref from u' = w' = q' = h' = xi_V' = h_ref' = 0",
                              free=["u", "w", "theta", "h", "xi_V", "h_ref"],
                              residuals=["u", "w", "q", "h", "xi_V", "h_ref"],
                              guess=_uav_loop_guess, at=["p_n", "p_e", "psi"]),
            kind="closed loop", default_point="trim")
    return registry


# ------------------------------------------------------------------------------------------------
# shared argument handling
# ------------------------------------------------------------------------------------------------

def _names(text, what):
    if text is None:
        return None
    items = [s.strip() for s in text.split(",")]
    if not all(items):
        raise ParameterError(what, "must be a comma-separated list of names", text)
    return items


def _floats(text, what):
    if text is None:
        return None
    try:
        return [float(s) for s in text.strip().strip("[]").split(",")]
    except ValueError:
        raise ParameterError(what, "must be a comma-separated list of numbers", text) from None


def _split_sets(entry, model, items):
    """--set items -> (model parameter overrides, trim parameters), each name checked."""
    sets = parse_sets(items)
    tnames = list(entry.trim.params) if entry.trim else []
    p, tp = {}, {}
    for k, v in sets.items():
        if isinstance(v, str):
            raise ParameterError(k, "must be a number", v)
        if k in model.param_names:
            p[k] = v
        elif k in tnames:
            tp[k] = v
        else:
            known = model.param_names + tnames
            raise ParameterError(k, f"unknown parameter of model '{entry.name}' "
                                    f"(known: {', '.join(known) or 'none'})")
    model.param_values(p)  # domains checked now, before any work
    return p, tp


def _point_args(parser):
    parser.add_argument("name", metavar="NAME", help="registered model (gnc-sym model list)")
    parser.add_argument("--trim", action="store_true",
                        help="linearise at the model's trim (see gnc-sym model list); without "
                             "--trim, --at, --x0, --u0 the point is the model's default one: "
                             "zero, or the trim for models whose zero point is not an operating "
                             "point (aerosonde, uav-altitude-loop)")
    parser.add_argument("--at", action="append", metavar="NAME=VALUE", default=[],
                        help="operating point by name (SI, rad); unnamed states/inputs are zero; "
                             "with --trim: the values the trim holds fixed")
    parser.add_argument("--x0", metavar="V1,V2,...", help="full state vector (model order)")
    parser.add_argument("--u0", metavar="V1,V2,...", help="full input vector (model order)")
    parser.add_argument("--set", action="append", metavar="PARAM=VALUE", default=[],
                        help="parameter value (and trim parameters such as Va)")
    parser.add_argument("--states", metavar="a,b,...", help="subsystem states, in this order")
    parser.add_argument("--inputs", metavar="c,d,...", help="subsystem inputs, in this order")
    parser.add_argument("--outputs", metavar="y,...",
                        help="rows of C and D, in this order (a model without declared outputs "
                             "has y = x: name states)")


def _default_trim(args, entry):
    """No point given and the model's default point is its trim (e.g. the UAV: V_a = 0 is not an
    operating point)."""
    return (not args.trim and not args.at and args.x0 is None and args.u0 is None
            and entry.default_point == "trim")


def _prepare(args):
    """Validate everything the command line names (no computation yet)."""
    from gnc_sym import checking
    registry = _registry()
    entry = registry.entry(args.name)
    model = registry.build(args.name)
    p, tp = _split_sets(entry, model, args.set)
    if _default_trim(args, entry):
        args.trim = True   # the model's documented default point (registry Entry.default_point)
    if tp and not args.trim:
        raise ParameterError(next(iter(tp)), "is a trim parameter; give it with --trim")
    states, inputs = _names(args.states, "states"), _names(args.inputs, "inputs")
    outputs = _names(args.outputs, "outputs")
    checking.subsystem(model, states, inputs, outputs)  # names checked now
    at = parse_sets(args.at)
    for k, v in at.items():
        if isinstance(v, str):
            raise ParameterError(k, "must be a number", v)
    x0, u0 = _floats(args.x0, "x0"), _floats(args.u0, "u0")
    checking.operating_point(model, at, x0, u0)  # names and lengths checked now
    if args.trim:
        if x0 is not None or u0 is not None:
            raise ParameterError("x0" if x0 is not None else "u0",
                                 "cannot be combined with --trim (use --at for the fixed values)")
        if entry.trim is None:
            raise ParameterError("trim", f"model '{args.name}' defines no trim; give the "
                                         "operating point with --at NAME=VALUE")
        if entry.trim.at is not None:
            bad = [k for k in at if k not in entry.trim.at]
            if bad:
                raise ParameterError(bad[0], f"with --trim, model '{args.name}' may only hold "
                                             f"{', '.join(entry.trim.at) or 'nothing'} fixed")
    return entry, model, p, tp, states, inputs, outputs, at, x0, u0


def _operating_point(args, entry, model, p, tp, at, x0, u0):
    from gnc_sym import checking

    registry = _registry()
    if args.trim:
        return registry.solve_trim(entry.name, p=p, tparams=tp, at=at)
    return checking.operating_point(model, at, x0, u0)


# ------------------------------------------------------------------------------------------------
# model list | show
# ------------------------------------------------------------------------------------------------

def _model_args(parser):
    sub = parser.add_subparsers(dest="action", required=True, metavar="{list,show}")
    s = sub.add_parser("list", help="every registered model")
    s.add_argument("--json", action="store_true")
    s = sub.add_parser("show", help="a model's equations (SymPy view of the CasADi model)")
    s.add_argument("name", metavar="NAME")
    s.add_argument("--latex", action="store_true", help="print LaTeX to paste")
    s.add_argument("--json", action="store_true")
    s.add_argument("--set", action="append", metavar="PARAM=VALUE", default=[],
                   help="substitute a parameter by a number")


def _fmt_vars(vs):
    return ", ".join(f"{v['name']}" + (f" [{v['unit']}]" if v.get("unit") else "") for v in vs)


def _list(args):
    registry = _registry()
    out = [registry.describe(n) for n in registry.names()]
    if args.json:
        print_json({"models": out})
        return 0
    for d in out:
        print(f"{d['name']}  ({d['kind']}; {d['description']})")
        print(f"  states:  {_fmt_vars(d['states'])}")
        print(f"  inputs:  {_fmt_vars(d['inputs']) or '-'}")
        if d["outputs"]:
            print(f"  outputs: {', '.join(d['outputs'])}")
        ps = ", ".join(f"{q['name']}={q['default']:g}" + (f" {q['unit']}" if q['unit'] else "")
                       + ("" if q["domain"] == "real" else f" ({q['domain']})")
                       for q in d["params"])
        print(f"  params:  {ps or '-'}")
        if d["trim"]:
            tp = ", ".join(f"{q['name']}={q['default']:g} {q['unit']}" for q in d["trim"]["params"])
            print(f"  trim:    {d['trim']['description']}" + (f"; --set {tp}" if tp else ""))
        print(f"  source:  {d['source']}")
    return 0


def _dot_latex(name):
    import sympy

    return r"\dot{" + sympy.latex(sympy.Symbol(name)) + "}"


def _show(args):
    import sympy

    from gnc_sym import checking
    from gnc_sym.symbolic import sympy_str

    registry = _registry()
    entry = registry.entry(args.name)
    model = registry.build(args.name)
    p, _tp = _split_sets(entry, model, args.set)
    if _tp:
        raise ParameterError(next(iter(_tp)), "is a trim parameter (used by linearise --trim)")
    shown = model.substitute(p) if p else model
    syms = checking.param_symbols(model)
    view = shown.to_sympy(symbols=syms)
    eqs = {n: view[n] for n in model.state_names}
    outs = {n: view[n] for n in model.output_names}
    lx = {n: f"{_dot_latex(n)} = {sympy.latex(e)}" for n, e in eqs.items()}
    lx.update({n: f"{sympy.latex(sympy.Symbol(n))} = {sympy.latex(e)}" for n, e in outs.items()})
    if args.json:
        d = registry.describe(args.name)
        d.update({"set": p, "equations": {n: sympy_str(e) for n, e in eqs.items()},
                  "output_equations": {n: sympy_str(e) for n, e in outs.items()}, "latex": lx})
        print_json({"model": d})
        return 0
    if args.latex:
        print(r"\begin{aligned}")
        lines = [f"{_dot_latex(n)} &= {sympy.latex(e)}" for n, e in eqs.items()]
        lines += [f"{sympy.latex(sympy.Symbol(n))} &= {sympy.latex(e)}" for n, e in outs.items()]
        print(" \\\\\n".join(lines))
        print(r"\end{aligned}")
        return 0
    print(f"{args.name}: {entry.description}")
    for n, e in eqs.items():
        print(f"  d{n}/dt = {sympy_str(e)}")
    for n, e in outs.items():
        print(f"  {n} = {sympy_str(e)}")
    return 0


def _run_model(args):
    return _list(args) if args.action == "list" else _show(args)


# ------------------------------------------------------------------------------------------------
# linearise
# ------------------------------------------------------------------------------------------------

def _linearise_args(parser):
    _point_args(parser)
    parser.add_argument("--symbolic", action="store_true",
                        help="keep the parameters not given with --set as symbols")
    parser.add_argument("--transfer-functions", action="store_true", dest="transfer_functions",
                        help="also Beard & McLain's chapter-5 coefficients (a_phi1 ... a_beta2) of "
                             "a fixed-wing model: book formulas and linearisation side by side")
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--json", action="store_true")
    g.add_argument("--latex", action="store_true", help="print the matrices as LaTeX")


# figures of a registered model that its equations do not use but the book's formulas do
# (the Aerosonde's linear drag C_D0 + C_Dalpha alpha of Table E.2): module, function
_BOOK_FIGURES = {"aerosonde": ("gnc_sym.models.uav", "aerosonde_params")}

#: The chapter-5 transfer functions the coefficients belong to ([BM12] §5.4).
TRANSFER_FUNCTIONS = {
    "phi/delta_a": "a_phi2 / (s (s + a_phi1))",
    "chi/phi": "(g / V_g) / s",
    "beta/delta_r": "a_beta2 / (s + a_beta1)",
    "theta/delta_e": "a_theta3 / (s^2 + a_theta1 s + a_theta2)",
    "h/theta": "V_a / s",
    "V_a/delta_t": "a_V2 / (s + a_V1)",
    "V_a/theta": "-a_V3 / (s + a_V1)",
}


def _transfer_functions(args, model, p, xs, us):
    """The "transfer_functions" entry of linearise: :func:`gnc_sym.fixedwing.transfer_function_coefficients`."""
    import importlib

    from gnc_sym import fixedwing

    book = {}
    if args.name in _BOOK_FIGURES:
        mod, fn = _BOOK_FIGURES[args.name]
        book = getattr(importlib.import_module(mod), fn)()
    res = fixedwing.transfer_function_coefficients(model, xs, us, p=p, book=book)
    res["transfer_functions"] = dict(TRANSFER_FUNCTIONS)
    return res


def _sym_list(M):
    from gnc_sym.symbolic import sympy_str

    return [[sympy_str(M[i, j]) for j in range(M.cols)] for i in range(M.rows)]


def _run_linearise(args):
    import numpy as np
    import sympy

    from gnc_sym import checking

    entry, model, p, tp, states, inputs, outputs, at, x0, u0 = _prepare(args)
    if args.transfer_functions:
        from gnc_sym.fixedwing import check_fixed_wing

        check_fixed_wing(model, "transfer-functions")   # refused before the trim
    xs, us = _operating_point(args, entry, model, p, tp, at, x0, u0)
    tf = _transfer_functions(args, model, p, xs, us) if args.transfer_functions else None
    numeric = {**{k: v for k, v in entry.fixed.items() if k not in p}, **p}
    lin = checking.linearisation(model, xs, us, p=numeric, states=states, inputs=inputs,
                                 symbolic=args.symbolic, numeric_params=numeric, outputs=outputs)
    poles = np.asarray(lin["poles"], dtype=complex)
    if args.json:
        mats = {k: (_sym_list(lin[k]) if args.symbolic else lin[k]) for k in "ABCD"}
        print_json({"linearise": {"model": args.name, "states": lin["states"],
                                  "inputs": lin["inputs"], "outputs": lin["outputs"],
                                  "x0": lin["x0"], "u0": lin["u0"], "params": lin["params"],
                                  **mats, "poles": poles,
                                  **({"transfer_functions": tf} if tf is not None else {})}})
        return 0
    mats = {k: (lin[k] if args.symbolic else sympy.Matrix(lin[k]) if lin[k].size else None)
            for k in "ABCD"}
    if args.latex:
        for k in "ABCD":
            M = mats[k]
            print(f"{k} = " + (sympy.latex(M, mat_delim="[") if M is not None and M.rows and M.cols
                               else r"\varnothing"))
        return 0
    where = ", ".join(f"{k}={v:g}" for k, v in {**lin["x0"], **lin["u0"]}.items())
    print(f"{args.name} linearised at {where or '(no states)'}" + (" (trim)" if args.trim else ""))
    print(f"states: {', '.join(lin['states'])}; inputs: {', '.join(lin['inputs']) or '-'}; "
          f"outputs: {', '.join(lin['outputs'])}")
    with np.printoptions(precision=6, suppress=False, linewidth=120):
        for k in "ABCD":
            M = lin[k]
            if args.symbolic:
                print(f"{k} = {sympy.sstr(M.tolist())}")
            else:
                print(f"{k} =\n{M}")
        print(f"poles = {np.round(poles, 8)}")
    if tf is not None:
        t = tf["trim"]
        print(f"chapter-5 coefficients at Va = {t['Va']:g} m/s, alpha* = {t['alpha']:.6g} rad "
              "(Beard & McLain 2012 §5.4):")
        print(f"  {'':9s} {'book':>14s} {'linearisation':>14s} {'difference':>12s}")
        for n, c in tf["coefficients"].items():
            tag = "" if c["book_is_exact"] else "  (book approximates)"
            print(f"  {n:9s} {c['book']:14.9g} {c['linearisation']:14.9g} "
                  f"{c['difference']:12.3g}{tag}")
        ex = tf["explained"]
        print(f"  a_V1: thrust along body x {ex['a_V1']['thrust_along_body_x']:.4g}, drag model "
              f"{ex['a_V1']['drag_model']:.4g} (C_D book {ex['a_V1']['C_D_book']:.5g}, model "
              f"{ex['a_V1']['C_D_model']:.5g}); a_V2: x cos(alpha*) = "
              f"{ex['a_V2']['cos_alpha']:.6g}")
        for k, v in tf["transfer_functions"].items():
            print(f"  {k} = {v}")
    return 0


# ------------------------------------------------------------------------------------------------
# check
# ------------------------------------------------------------------------------------------------

def _check_args(parser):
    _point_args(parser)
    for k in "ABCD":
        parser.add_argument(f"--{k}", metavar="M", dest=f"mat_{k}",
                            help=f"hand-worked {k}: [[..],[..]] rows, [a,b,c] a column, numbers or "
                                 "expressions in the model's symbols")
    parser.add_argument("--rtol", type=float, default=_RTOL,
                        help=f"relative tolerance of numeric entries (default {_RTOL:g})")
    parser.add_argument("--atol", type=float, default=_ATOL,
                        help=f"absolute tolerance of numeric entries (default {_ATOL:g})")
    parser.add_argument("--json", action="store_true")


def _shown(v):
    return f"{v:.10g}" if isinstance(v, float) else str(v)


def _run_check(args):
    from gnc_sym import checking

    for k in ("rtol", "atol"):
        v = getattr(args, k)
        if not (v >= 0 and v < float("inf")):
            raise ParameterError(k, "must be >= 0", v)
    entry, model, p, tp, states, inputs, outputs, at, x0, u0 = _prepare(args)
    given = {k: getattr(args, f"mat_{k}") for k in "ABCD" if getattr(args, f"mat_{k}") is not None}
    checking.parse_given(model, given, states, inputs, outputs)  # refuse before the trim
    xs, us = _operating_point(args, entry, model, p, tp, at, x0, u0)
    res = checking.check_linearisation(model, given, xs, us, p=p, states=states, inputs=inputs,
                                       symbolic_fixed=entry.fixed, rtol=args.rtol, atol=args.atol,
                                       outputs=outputs)
    if args.json:
        print_json(res)
        return 0
    c = res["check"]
    bad = [e for e in c["entries"] if not e["equal"]]
    n = len(c["entries"])
    if c["verdict"] == "identical":
        print(f"identical: all {n} entries of {', '.join(sorted(given))} are the model's "
              "(symbols by SymPy equivalence, numbers exactly)")
        return 0
    if c["equal"]:
        near = [e for e in c["entries"] if e["verdict"] == "within_tolerance"]
        where = ", ".join(f"{e['matrix']}[{e['row']},{e['col']}]" for e in near[:6])
        more = f" and {len(near) - 6} more" if len(near) > 6 else ""
        print(f"equal within rtol {args.rtol:g}, atol {args.atol:g} (not shown identical): "
              f"{len(near)} of {n} entries ({where}{more}) agree at the points tried "
              f"(up to {c['points']}); largest relative gap {c['max_rel_gap']:.3g}; the other "
              f"{n - len(near)} are identical")
        return 0
    print(f"NOT equal: {len(bad)} of {n} entries differ")
    for e in bad:
        print(f"  {e['matrix']}[{e['row']},{e['col']}]: given {_shown(e['given'])}, "
              f"model {_shown(e['model'])}")
    ce = c["counterexample"]
    if ce:
        pt = ", ".join(f"{k}={v:g}" for k, v in ce["point"].items())
        print(f"  counterexample at {pt}:")
        for e in ce["entries"]:
            print(f"    {e['matrix']}[{e['row']},{e['col']}]: given {_shown(e['given'])}, "
                  f"model {_shown(e['model'])}")
    return 0


COMMANDS = {
    "model": Command("list the registered models or show one's equations", _model_args,
                     _run_model),
    "linearise": Command("exact linearisation at an operating point or trim (numbers or symbols)",
                         _linearise_args, _run_linearise),
    "check": Command("check hand-worked A, B, C, D against the model's linearisation",
                     _check_args, _run_check),
}
