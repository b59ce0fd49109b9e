"""FMI 2.0 export of models and closed loops (Co-Simulation and Model Exchange).

An :class:`FmuSystem` is a sampled-data system written as CasADi SX expressions,

.. math::
    \\dot x_c = f(x_c, x_d, u, p) \\quad\\text{between samples},\\qquad
    x_d \\leftarrow g(x_c, x_d, u, p) \\quad\\text{at } t_0 + k h,\\qquad
    y = o(x_c, x_d, u, p),

with continuous states ``x_c``, sampled states ``x_d`` held between samples (a zero-order-hold
control, a waypoint index), inputs ``u``, parameters ``p`` and outputs ``y``, every element named.
A plain :class:`gnc_sym.model.Model` is the case without ``x_d`` (:meth:`FmuSystem.from_model`).

:func:`export_fmu` writes it as one FMU (a zip): ``modelDescription.xml`` (variables named as in
the model, parameters tunable with start values, units, descriptions and domains; generation tool
and GUID), ``binaries/linux64/<id>.so`` and ``sources/`` (the CasADi-generated C, the call layer of
:mod:`gnc_sym.cexport`, the one FMI wrapper ``fmi2_wrapper.c`` for every model, the FMI headers
and a Makefile, so that it builds elsewhere).

- Co-Simulation: ``fmi2DoStep(H)`` runs H/h classical RK4 steps of the toolkit's step
  (:func:`gnc_sym.simulate.rk4`), each followed by the sample, so the communication step may be
  larger than the integration step; the trajectory is gnc_sym's to rounding.
- Model Exchange: ``fmi2GetDerivatives`` evaluates f in the generated C, samples are time events
  (``nextEventTime = t_0 + k h``), and ``fmi2GetDirectionalDerivative`` uses CasADi's exact
  Jacobian ∂(ẋ_c, y)/∂(x_c, u).

Bad input inside the FMU (NaN, unknown value reference, a parameter outside its domain or
breaking a rule, a call out of the FMI state machine) returns ``fmi2Error`` with a message through
the logger callback naming the variable.

References: Modelica Association, *Functional Mock-up Interface for Model Exchange and
Co-Simulation*, version 2.0.1 (2019), §2.2 (modelDescription.xml), §3 (ME), §4 (CS); the
Modelica Association's Reference FMUs (one shared wrapper, one table of variables).
"""
from __future__ import annotations

import dataclasses
import datetime
import hashlib
import os
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import casadi as ca
import numpy as np

from gnc_sym import cexport
from gnc_sym.codegen import CompileError, cache_dir, find_compiler
from gnc_sym.errors import GncError, OutputExistsError, ParameterError
from gnc_sym.io import file_mode
from gnc_sym.model import check_value
from gnc_sym.simulate import rk4

__all__ = ["Signal", "Parameter", "Rule", "FmuSystem", "export_fmu", "check_output_path", "fmu_sources", "model_description", "KINDS", "check_kind", "FMU_CFLAGS"]

#: FMU kinds: ``cs`` (Co-Simulation), ``me`` (Model Exchange).
KINDS = ("cs", "me")

#: Flags the FMU's shared library is built with (the sources build warning-free with them).
FMU_CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-fPIC", "-shared",
              "-fvisibility=hidden")
_DOMAIN_CODE = {"real": 0, "positive": 1, "nonnegative": 2, "nonzero": 3}
_TEMPLATES = Path(__file__).with_name("templates")
_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")


def check_kind(kind):
    """``kind`` if it is an FMI 2.0 interface type of this exporter, ``cs`` (Co-Simulation) or
    ``me`` (Model Exchange); a :class:`ParameterError` naming ``kind`` otherwise."""
    if kind not in KINDS:
        raise ParameterError("kind", "must be 'cs' or 'me'", kind)
    return kind


@dataclasses.dataclass
class Signal:
    """A named scalar signal of an FMU (state, sampled state, input or output)."""

    name: str
    unit: str = ""
    doc: str = ""
    start: float = 0.0


@dataclasses.dataclass
class Parameter:
    """A named parameter: default (the FMU's start value), unit, domain, doc; ``fixed`` ones are
    set only before the end of initialization, the others are tunable during the run."""

    name: str
    default: float
    unit: str = ""
    domain: str = "real"
    doc: str = ""
    fixed: bool = False


@dataclasses.dataclass
class Rule:
    """A rule on the parameters beyond their domains: ``expr(p) > 0`` must hold; ``name`` is the
    parameter reported and ``text`` the rule (e.g. ``R``, "must be shorter than every leg")."""

    name: str
    expr: ca.SX
    text: str


class FmuSystem:
    """A sampled-data system ready for FMI export (see the module text for the equations).

    Parameters
    ----------
    name : str
        Model identifier (a C identifier): the FMU's ``modelIdentifier``, the library name and
        the prefix of every generated C symbol.
    xc, xd, u : list of (SX symbol, Signal)
        Continuous states, sampled states and inputs, each a scalar SX symbol with its signal.
    p : list of (SX symbol, Parameter)
        Parameters.
    xdot : SX
        ẋ_c = f(x_c, x_d, u, p), one element per continuous state.
    sample : SX, optional
        x_d⁺ = g(x_c, x_d, u, p), one element per sampled state (required when there are).
    y : list of (SX, Signal)
        Outputs o(x_c, x_d, u, p) with their names (``Signal.start`` unused).
    h : float
        Integration step (RK4) and sample period (s); the FMU parameter ``step_name``.
    step_name : str
        Name of the step parameter (default ``h``; must not be another variable's name).
    rules : list of Rule
        Extra rules on the parameters, checked by the exporter and by the FMU.
    description : str
        The FMU's description.
    stop_time : float, optional
        The ``DefaultExperiment`` stop time (s) written into the FMU.
    """

    def __init__(self, name, xc, xd, u, p, xdot, sample=None, y=(), h=0.1, step_name="h",
                 rules=(), description="", stop_time=None):
        cexport._check_ident(name, "name")
        self.name, self.description, self.stop_time = name, description, stop_time
        self.xc, self.xd, self.u, self.p, self.y = list(xc), list(xd), list(u), list(p), list(y)
        self.rules = list(rules)
        self.step_name = step_name
        self.h = check_value(step_name, h, "positive")
        names = ([s.name for _, s in self.xc + self.xd + self.u] + [q.name for _, q in self.p]
                 + [step_name] + [s.name for _, s in self.y])
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ParameterError("names", "every variable of an FMU needs its own name "
                                          f"(twice: {', '.join(dup)})")
        for _, q in self.p:
            if q.domain not in _DOMAIN_CODE:
                raise ParameterError(q.name, f"domain must be one of {sorted(_DOMAIN_CODE)}", q.domain)
            check_value(q.name, q.default, q.domain)
        self.sym_xc = ca.vertcat(*[s for s, _ in self.xc]) if self.xc else ca.SX(0, 1)
        self.sym_xd = ca.vertcat(*[s for s, _ in self.xd]) if self.xd else ca.SX(0, 1)
        self.sym_u = ca.vertcat(*[s for s, _ in self.u]) if self.u else ca.SX(0, 1)
        self.sym_p = ca.vertcat(*[s for s, _ in self.p]) if self.p else ca.SX(0, 1)
        self.xdot = ca.SX(xdot) if self.xc else ca.SX(0, 1)
        if self.xdot.numel() != len(self.xc):
            raise ValueError(f"xdot has {self.xdot.numel()} elements for {len(self.xc)} states")
        if self.xd and sample is None:
            raise ValueError("sampled states need a sample expression")
        self.sample_expr = ca.SX(sample) if self.xd else ca.SX(0, 1)
        if self.sample_expr.numel() != len(self.xd):
            raise ValueError(f"sample has {self.sample_expr.numel()} elements for {len(self.xd)} "
                             "sampled states")
        self.y_expr = ca.vertcat(*[e for e, _ in self.y]) if self.y else ca.SX(0, 1)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_model(cls, model, h, x0=None, u0=None, outputs=None, name=None, step_name="h",
                   params=None, hold=()):
        """FMU of a :class:`gnc_sym.model.Model` (or a loop composed by
        :func:`gnc_sym.model.interconnect`): states, inputs, parameters and outputs as declared.

        ẋ = f(x, u, p) (``model.f_expl_expr``), outputs y = h(x, u, p) (``model.outputs``, or
        ``outputs``: dict name -> SX of the model's symbols). The states with a discrete update
        (``Model.set_update``) and the internal signals named in ``hold`` become sampled states
        x_d: at every sample x_d⁺ = (update(x), s(x⁺)), the held signals evaluated after the
        update and held over the step, exactly as :meth:`gnc_sym.model.Model.step` with the same
        ``hold`` (a sampled autopilot and its waypoint index). Every state is also an FMU output
        (causality ``output``, start from ``x0``, by name or full length). ``params`` overrides
        parameter defaults (checked against their domains).
        """
        from .errors import ModelError

        x0 = model.state_vector(x0, missing="zero") if isinstance(x0, dict) or x0 is None \
            else np.asarray(x0, float).ravel()
        u0 = np.zeros(len(model.inputs)) if u0 is None else np.asarray(u0, float).ravel()
        if x0.size != len(model.states):
            raise ParameterError("x0", f"must have {len(model.states)} values", x0.size)
        if u0.size != len(model.inputs):
            raise ParameterError("u0", f"must have {len(model.inputs)} values", u0.size)
        hold = tuple(hold)
        for n in hold:
            if n not in model.signals:
                raise ModelError(f"model '{model.name}': cannot hold '{n}': it is not an "
                                 f"internal signal (signals: {', '.join(model.signals) or 'none'})")
        pv = dict(zip(model.param_names, model.param_values(params)))
        sampled = [v for v in model.states if v.name in model.updates]
        cont = [v for v in model.states if v.name not in model.updates]
        start = dict(zip(model.state_names, x0.tolist()))
        xc = [(v.sym, Signal(v.name, v.unit, v.doc, start[v.name])) for v in cont]
        xd = [(v.sym, Signal(v.name, v.unit, v.doc, start[v.name])) for v in sampled]
        xd += [(model.signals[n][0], Signal(n, model.output_units.get(n, ""),
                                            "held over the step (sampled)", 0.0)) for n in hold]
        u = [(v.sym, Signal(v.name, v.unit, v.doc, float(s))) for v, s in zip(model.inputs, u0)]
        p = [(v.sym, Parameter(v.name, pv[v.name], v.unit, v.domain, v.doc)) for v in model.params]
        xdot = model.resolve(ca.vertcat(*[model._f[v.name] for v in cont]), keep=hold) \
            if cont else ca.SX(0, 1)
        sample = None
        if xd:
            upd = ca.vertcat(*[model.resolve(model.updates[v.name]) for v in sampled]) \
                if sampled else ca.SX(0, 1)
            held = ca.vertcat(*[model.resolve(model.signals[n][1]) for n in hold]) if hold \
                else ca.SX(0, 1)
            if sampled:   # the held signals see the updated states (x⁺), as in Model.step
                held = ca.substitute(held, ca.vertcat(*[v.sym for v in sampled]), upd)
            sample = ca.vertcat(upd, held)
        taken = {v.name for v in model.states} | set(hold)
        outs = ({n: model.resolve(e, keep=hold) for n, e in model.outputs.items() if n not in taken}
                if outputs is None else outputs)
        y = [(ca.SX(e), Signal(n, model.output_units.get(n, ""))) for n, e in outs.items()]
        return cls(name or model.name, xc, xd, u, p, xdot, sample=sample, y=y, h=h,
                   step_name=step_name, description=model.description or model.name)

    # ------------------------------------------------------------------ functions
    def functions(self):
        """The CasADi Functions the FMU's C is generated from, named ``<name>_<role>``.

        ``rhs(xc, xd, u, p) -> xcdot``, ``sample(...) -> xd_next``, ``out(...) -> y``,
        ``rk4(xc, xd, u, p, h) -> (xc_next, xd_next)`` (RK4 with x_d and u held, then the sample
        at the end of the step; named ``rk4`` so that a struct API's ``<name>_step`` never collides), ``check(p) -> c`` (rules, c > 0 required), and
        ``jac(xc, xd, u, p) -> J`` = ∂(ẋ_c, y)/∂(x_c, u), dense.
        """
        n = self.name
        args = [self.sym_xc, self.sym_xd, self.sym_u, self.sym_p]
        an = ["xc", "xd", "u", "p"]
        F = {}
        F["rhs"] = ca.Function(f"{n}_rhs", args, [self.xdot], an, ["xcdot"])
        F["sample"] = ca.Function(f"{n}_sample", args, [self.sample_expr], an, ["xd_next"])
        F["out"] = ca.Function(f"{n}_out", args, [self.y_expr], an, ["y"])
        hs = ca.SX.sym("h")
        if self.xc:
            xc_next = rk4(lambda xx: ca.substitute(self.xdot, self.sym_xc, xx), self.sym_xc, hs)
        else:
            xc_next = ca.SX(0, 1)
        xd_next = (ca.substitute(self.sample_expr, self.sym_xc, xc_next) if self.xd
                   else ca.SX(0, 1))
        F["step"] = ca.Function(f"{n}_rk4", args + [hs], [xc_next, xd_next], an + ["h"],
                                ["xc_next", "xd_next"])
        checks = ca.vertcat(*[r.expr for r in self.rules]) if self.rules else ca.SX(0, 1)
        F["check"] = ca.Function(f"{n}_check", [self.sym_p], [checks], ["p"], ["c"])
        top = ca.vertcat(self.xdot, self.y_expr)
        J = ca.densify(ca.jacobian(top, ca.vertcat(self.sym_xc, self.sym_u)))
        F["jac"] = ca.Function(f"{n}_jac", args, [J], an, ["J"])
        return F

    def param_defaults(self):
        """Parameter defaults as a dict, the step included."""
        d = {q.name: q.default for _, q in self.p}
        d[self.step_name] = self.h
        return d

    def with_params(self, values):
        """A copy with parameter start values replaced (checked: names, domains, rules).

        Raises :class:`ParameterError` naming the parameter and the rule.
        """
        values = dict(values or {})
        known = [q.name for _, q in self.p] + [self.step_name]
        for k in values:
            if k not in known:
                raise ParameterError(k, f"unknown parameter of FMU '{self.name}' "
                                        f"(known: {', '.join(known)})")
        p = [(s, dataclasses.replace(q, default=check_value(q.name, values[q.name], q.domain))
              if q.name in values else q) for s, q in self.p]
        h = check_value(self.step_name, values.get(self.step_name, self.h), "positive")
        out = FmuSystem(self.name, self.xc, self.xd, self.u, p, self.xdot,
                        self.sample_expr if self.xd else None, self.y, h, self.step_name,
                        self.rules, self.description, self.stop_time)
        out.check_rules()
        return out

    def check_rules(self):
        """Evaluate the rules at the parameter defaults; :class:`ParameterError` on the first broken one."""
        if not self.rules:
            return
        c = ca.Function("c", [self.sym_p], [ca.vertcat(*[r.expr for r in self.rules])])
        vals = np.array(c([q.default for _, q in self.p])).ravel()
        for r, v in zip(self.rules, vals):
            if not v > 0:
                raise ParameterError(r.name, r.text, dict((q.name, q.default) for _, q in self.p)
                                     .get(r.name))

    @property
    def variables(self):
        """All FMU variables in value-reference order: list of (kind, name, Signal/Parameter)."""
        out = [("xc", s.name, s) for _, s in self.xc]
        out += [("xd", s.name, s) for _, s in self.xd]
        out += [("u", s.name, s) for _, s in self.u]
        out += [("p", q.name, q) for _, q in self.p]
        out += [("h", self.step_name, Parameter(self.step_name, self.h, "s", "positive",
                                                "integration step (RK4) and sample period", True))]
        out += [("y", s.name, s) for _, s in self.y]
        return out

    def __repr__(self):
        return (f"FmuSystem({self.name!r}, xc={[s.name for _, s in self.xc]}, "
                f"xd={[s.name for _, s in self.xd]}, u={[s.name for _, s in self.u]}, "
                f"p={[q.name for _, q in self.p]}, y={[s.name for _, s in self.y]})")


# ------------------------------------------------------------------------------------ C sources
def _c_str(s):
    return '"' + str(s).replace("\\", "\\\\").replace('"', '\\"') + '"'


def _config_header(sys_, kind, guid):
    nx, nd, nu, npar, ny = len(sys_.xc), len(sys_.xd), len(sys_.u), len(sys_.p), len(sys_.y)
    var = sys_.variables
    names = [n for _, n, _ in var] + [f"der({s.name})" for _, s in sys_.xc]
    start = [s.start for _, s in sys_.xc + sys_.xd + sys_.u] + [q.default for _, q in sys_.p] + [sys_.h]
    dom = [_DOMAIN_CODE[q.domain] for _, q in sys_.p] or [0]
    fixed = [int(q.fixed) for _, q in sys_.p] or [0]
    rules_n = [_c_str(r.name) for r in sys_.rules] or ['""']
    rules_t = [_c_str(r.text) for r in sys_.rules] or ['""']
    n = sys_.name
    lines = [
        f"/* gnc_model_config.h of {n}: generated by gnc_sym.fmu (the per-model table of the FMI wrapper). */",
        "#ifndef GNC_MODEL_CONFIG_H", "#define GNC_MODEL_CONFIG_H",
        f'#include "{n}_call.h"', "",
        f"#define GNC_GUID {_c_str(guid)}",
        f"#define GNC_MODEL_NAME {_c_str(n)}",
        f"#define GNC_KIND {0 if kind == 'cs' else 1}",
        f"#define GNC_NX {nx}", f"#define GNC_ND {nd}", f"#define GNC_NU {nu}",
        f"#define GNC_NP {npar}", f"#define GNC_NY {ny}", f"#define GNC_NR {len(sys_.rules)}",
        "#define GNC_HAS_JAC 1",
        f"#define GNC_RHS {n}_rhs_call", f"#define GNC_SAMPLE {n}_sample_call",
        f"#define GNC_OUT {n}_out_call", f"#define GNC_STEP {n}_rk4_call",
        f"#define GNC_CHECK {n}_check_call", f"#define GNC_JAC {n}_jac_call", "",
        f"static const char* const GNC_NAMES[{len(names)}] = {{{', '.join(map(_c_str, names))}}};",
        f"static const double GNC_START[{len(start)}] = {{{', '.join(repr(float(v)) for v in start)}}};",
        f"static const int GNC_DOMAIN[{len(dom)}] = {{{', '.join(map(str, dom))}}};",
        f"static const int GNC_FIXED[{len(fixed)}] = {{{', '.join(map(str, fixed))}}};",
        f"static const char* const GNC_RULE_NAME[{len(rules_n)}] = {{{', '.join(rules_n)}}};",
        f"static const char* const GNC_RULE_TEXT[{len(rules_t)}] = {{{', '.join(rules_t)}}};",
        "", "#endif", "",
    ]
    return "\n".join(lines)


def fmu_sources(sys_, kind="cs", guid="{00000000-0000-0000-0000-000000000000}"):
    """The C sources of an FMU as a dict file name -> text (what goes into ``sources/``).

    ``<id>_casadi.c/.h`` (CasADi's C of :meth:`FmuSystem.functions`), ``<id>_call.c/.h`` (the
    no-malloc call layer, :func:`gnc_sym.cexport.call_layer_source`), ``gnc_model_config.h``,
    ``fmi2_wrapper.c`` and the FMI 2.0 headers (2-clause BSD, Modelica Association), and a
    ``Makefile`` building ``<id>.so``. A ``kind`` other than ``cs`` or ``me`` is refused
    (:class:`ParameterError`) before anything is generated.
    """
    check_kind(kind)
    F = list(sys_.functions().values())
    n = sys_.name
    csrc, chdr = cexport.casadi_sources(F, f"{n}_casadi")
    lh, ls = cexport.call_layer_source(F, f"{n}_casadi.h", f"{n}_call.h")
    files = {f"{n}_casadi.c": csrc, f"{n}_casadi.h": chdr, f"{n}_call.h": lh, f"{n}_call.c": ls,
             "gnc_model_config.h": _config_header(sys_, kind, guid),
             "fmi2_wrapper.c": (_TEMPLATES / "fmi2_wrapper.c").read_text()}
    for h in _HEADERS:
        files[h] = (_TEMPLATES / h).read_text()
    flags = " ".join(FMU_CFLAGS)
    files["Makefile"] = "\n".join([
        f"# Builds {n}.so, the binary of the FMU (generated by gnc_sym.fmu)",
        f"CFLAGS = {flags}", "LDLIBS = -lm", "",
        f"{n}.so: fmi2_wrapper.c {n}_call.c {n}_casadi.c gnc_model_config.h",
        f"\t$(CC) $(CFLAGS) -o {n}.so fmi2_wrapper.c {n}_call.c {n}_casadi.c $(LDLIBS)", "",
        f"clean:\n\trm -f {n}.so", "", ".PHONY: clean", ""])
    return files


def _compile(files, name):
    """Build ``<name>.so`` from the sources (cached under gnc_sym's cache by their hash)."""
    cc = find_compiler()
    if cc is None:
        raise GncError("FMU export needs a C compiler (set CC, or install cc/gcc)")
    key = hashlib.sha256()
    for k in sorted(files):
        key.update(k.encode() + b"\0" + files[k].encode() + b"\0")
    key.update(" ".join(cc + list(FMU_CFLAGS)).encode())
    lib = cache_dir() / f"fmu_{name}_{key.hexdigest()[:24]}.so"
    if lib.exists():
        return lib
    with tempfile.TemporaryDirectory(prefix="gnc_sym_fmu_") as tmp:
        for k, text in files.items():
            (Path(tmp) / k).write_text(text)
        out = Path(tmp) / f"{name}.so"
        srcs = [str(Path(tmp) / s) for s in ("fmi2_wrapper.c", f"{name}_call.c", f"{name}_casadi.c")]
        proc = subprocess.run([*cc, *FMU_CFLAGS, "-o", str(out), *srcs, "-lm"],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            tail = "\n".join(proc.stderr.strip().splitlines()[-20:])
            raise CompileError(f"compiling the FMU {name} failed:\n{tail}")
        fd, tmp_lib = tempfile.mkstemp(prefix=f".fmu_{name}_", suffix=".so.tmp", dir=lib.parent)
        os.close(fd)
        shutil.copyfile(out, tmp_lib)
        os.replace(tmp_lib, lib)
    return lib


# ------------------------------------------------------------------------------------ XML
def _fmt(v):
    return repr(float(v))


def _unit_definition(unit):
    """``<Unit name=...>`` with its ``<BaseUnit>`` (SI exponents and factor, FMI 2.0.4 §2.2.2)
    from :func:`gnc_sym.units.fmi_base_units`; a unit pint does not know keeps its name only."""
    from gnc_sym.errors import ModelError
    from gnc_sym.units import fmi_base_units

    try:
        base = fmi_base_units(unit)
    except ModelError:
        base = None
    if base is None or any(not float(v).is_integer() for k, v in base.items() if k != "factor"):
        return f"    <Unit name={quoteattr(unit)}/>\n"
    attrs = "".join(f' {k}="{int(v)}"' for k, v in base.items() if k != "factor")
    if "factor" in base:
        attrs += f' factor="{_fmt(base["factor"])}"'
    return f"    <Unit name={quoteattr(unit)}>\n      <BaseUnit{attrs}/>\n    </Unit>\n"


def model_description(sys_, kind, guid, stop_time=None):
    """The ``modelDescription.xml`` text (FMI 2.0) of ``sys_`` for ``kind`` (``cs`` or ``me``)."""
    from gnc_sym import __version__ as ver

    check_kind(kind)

    nx = len(sys_.xc)
    var = sys_.variables
    rows, units = [], []
    index = {}

    def unit_attr(u):
        if u:
            if u not in units:
                units.append(u)
            return f" unit={quoteattr(u)}"
        return ""

    for vr, (k, name, obj) in enumerate(var):
        desc = f" description={quoteattr(obj.doc)}" if obj.doc else ""
        if k == "xc":
            head = 'causality="output" variability="continuous" initial="exact"'
            real = f'<Real start="{_fmt(obj.start)}"{unit_attr(obj.unit)}/>'
        elif k == "xd":
            head = 'causality="output" variability="discrete" initial="exact"'
            real = f'<Real start="{_fmt(obj.start)}"{unit_attr(obj.unit)}/>'
        elif k == "u":
            head = 'causality="input" variability="continuous"'
            real = f'<Real start="{_fmt(obj.start)}"{unit_attr(obj.unit)}/>'
        elif k in ("p", "h"):
            head = f'causality="parameter" variability="{"fixed" if obj.fixed else "tunable"}" initial="exact"'
            extra = ' min="0"' if obj.domain in ("nonnegative",) else ""
            real = f'<Real start="{_fmt(obj.default)}"{unit_attr(obj.unit)}{extra}/>'
            if obj.domain != "real":
                rule = {"positive": "> 0", "nonnegative": ">= 0", "nonzero": "!= 0"}[obj.domain]
                doc = f"{obj.doc} (domain: {rule})" if obj.doc else f"domain: {rule}"
                desc = f" description={quoteattr(doc)}"
        else:  # y
            head = 'causality="output" variability="continuous" initial="calculated"'
            real = f"<Real{unit_attr(obj.unit)}/>"
        index[name] = vr + 1
        rows.append(f'    <ScalarVariable name={quoteattr(name)} valueReference="{vr}" {head}{desc}>\n'
                    f"      {real}\n    </ScalarVariable>")
    n_var = len(var)
    der_index = []
    if kind == "me":
        for i, (_, s) in enumerate(sys_.xc):
            vr = n_var + i
            der_index.append(vr + 1)
            u = f" unit={quoteattr(s.unit + '/s')}" if s.unit else ""
            if s.unit and s.unit + "/s" not in units:
                units.append(s.unit + "/s")
            rows.append(f'    <ScalarVariable name={quoteattr("der(" + s.name + ")")} '
                        f'valueReference="{vr}" causality="local" variability="continuous" '
                        f'initial="calculated">\n      <Real derivative="{index[s.name]}"{u}/>\n'
                        "    </ScalarVariable>")
    outputs = [index[n] for k, n, _ in var if k in ("xc", "xd", "y")]
    initial = sorted([index[n] for k, n, _ in var if k == "y"] + der_index)
    unit_defs = "".join(_unit_definition(u) for u in units)
    caps = ('canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false" '
            'maxOutputDerivativeOrder="0" canRunAsynchronuously="false" '
            if kind == "cs" else 'completedIntegratorStepNotNeeded="true" ')
    tag = "CoSimulation" if kind == "cs" else "ModelExchange"
    stop = f' stopTime="{_fmt(stop_time)}"' if stop_time else ""
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    xml = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(sys_.name)} guid="{guid}"'
        f" description={quoteattr(sys_.description or sys_.name)}"
        f' generationTool="gnc_sym {ver} (CasADi {ca.__version__})"'
        f' generationDateAndTime="{now}" variableNamingConvention="structured"'
        ' numberOfEventIndicators="0">',
        f'  <{tag} modelIdentifier="{sys_.name}" needsExecutionTool="false"'
        ' canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false"'
        f' canGetAndSetFMUstate="false" canSerializeFMUstate="false"'
        f' providesDirectionalDerivative="true" {caps.strip()}/>',
    ]
    if units:
        xml += ["  <UnitDefinitions>", unit_defs.rstrip("\n"), "  </UnitDefinitions>"]
    xml += ['  <LogCategories>', '    <Category name="logStatusError" description="errors"/>',
            '    <Category name="logAll" description="everything"/>', "  </LogCategories>",
            f'  <DefaultExperiment startTime="0.0"{stop} stepSize="{_fmt(sys_.h)}"/>',
            "  <ModelVariables>", *rows, "  </ModelVariables>", "  <ModelStructure>"]
    if outputs:
        xml += ["    <Outputs>", *[f'      <Unknown index="{i}"/>' for i in outputs], "    </Outputs>"]
    if der_index:
        xml += ["    <Derivatives>", *[f'      <Unknown index="{i}"/>' for i in der_index],
                "    </Derivatives>"]
    if initial:
        xml += ["    <InitialUnknowns>", *[f'      <Unknown index="{i}"/>' for i in initial],
                "    </InitialUnknowns>"]
    xml += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(xml)


# ------------------------------------------------------------------------------------ export
def check_output_path(path, force=False):
    """Refuse an FMU path before any work: not ``*.fmu``, a missing folder, a folder, or an existing
    file without ``force`` (:class:`ParameterError` / :class:`OutputExistsError`). Returns a Path."""
    path = Path(path)
    if path.suffix != ".fmu":
        raise ParameterError("out", "must be a file name ending in .fmu", str(path))
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ParameterError("out", "folder does not exist", str(parent))
    if path.is_dir():
        raise OutputExistsError(f"output '{path}' is a folder")
    if path.exists() and not force:
        raise OutputExistsError(f"file '{path}' exists; pass force=True to overwrite it")
    return path


def export_fmu(system, path, kind="cs", force=False, params=None, stop_time=None):
    """Write ``system`` as an FMI 2.0 FMU (zip) at ``path``.

    Every refusal comes before any work: ``kind`` not ``cs``/``me``, a path not ending in
    ``.fmu``, a missing folder, an existing file without ``force``, an unknown parameter or a
    value outside its domain or rules (``params``: start values by name). The zip is written to
    a temporary name in the same folder and moved onto ``path`` when complete.

    Parameters
    ----------
    system : FmuSystem
    path : str or os.PathLike
        The ``.fmu`` file to write.
    kind : {"cs", "me"}
        Co-Simulation or Model Exchange.
    force : bool
        Overwrite an existing file.
    params : dict, optional
        Start values of parameters (and of the step ``system.step_name``) by name.
    stop_time : float, optional
        ``DefaultExperiment stopTime`` (default ``system.stop_time``).

    Returns
    -------
    dict with ``path``, ``kind``, ``guid``, ``model_identifier``, ``variables`` (names by role).
    """
    check_kind(kind)
    path = check_output_path(path, force)
    system = system.with_params(params) if params else system
    system.check_rules()
    stop_time = system.stop_time if stop_time is None else stop_time
    # GUID: a name-based UUID of the sources and the description without GUID and date, so the
    # same export gives the same GUID and any change gives another one.
    files0 = fmu_sources(system, kind)
    xml0 = model_description(system, kind, "{}", stop_time)
    digest = hashlib.sha256("".join(files0[k] for k in sorted(files0)).encode()
                            + "\n".join(line for line in xml0.splitlines()
                                        if "generationDateAndTime" not in line).encode())
    guid = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "gnc_sym:" + digest.hexdigest())) + "}"
    files = fmu_sources(system, kind, guid)
    xml = model_description(system, kind, guid, stop_time)
    lib = _compile(files, system.name)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp",
                                   dir=path.parent or ".")
    except OSError as e:     # name the user's file, not the temporary
        raise OSError(e.errno, e.strerror, str(path)) from None
    os.close(fd)
    try:
        os.chmod(tmp, file_mode())     # mkstemp's 0600 -> what any new file gets (0644)
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", xml)
            z.write(lib, f"binaries/linux64/{system.name}.so")
            for k in sorted(files):
                z.writestr(f"sources/{k}", files[k])
            z.writestr("documentation/licenses/fmi2-headers.txt",
                       "The FMI 2.0 headers in sources/ (fmi2Functions.h, fmi2FunctionTypes.h,\n"
                       "fmi2TypesPlatform.h) are Copyright (C) 2008-2011 MODELISAR consortium,\n"
                       "2012-2019 Modelica Association Project \"FMI\", under the 2-Clause BSD\n"
                       "License stated at the top of each file.\n")
        os.replace(tmp, path)
    except OSError as e:     # a full disk or a read-only folder: the user's file, by name
        raise OSError(e.errno, e.strerror, str(path)) from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return {"path": str(path), "kind": kind, "guid": guid, "model_identifier": system.name,
            "variables": {"states": [s.name for _, s in system.xc],
                          "sampled": [s.name for _, s in system.xd],
                          "inputs": [s.name for _, s in system.u],
                          "parameters": [q.name for _, q in system.p] + [system.step_name],
                          "outputs": [s.name for _, s in system.xc + system.xd + system.y]}}
