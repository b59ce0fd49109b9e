"""Exported C with a struct API: named fields, parameters at run time, no malloc, every symbol prefixed.

CasADi's generated C follows its own calling convention, ``f(arg, res, iw, w, mem)`` with
pointer arrays and work vectors sized by ``f_work``. This module puts two thin layers on top of
it (the CasADi-level functions stay available underneath):

- a **call layer** (:func:`call_layer_source`): ``int <fname>_call(const double** arg, double** res)``
  for each Function, its work vectors on the stack with sizes fixed at generation time (no
  allocation, re-entrant); the FMI wrapper of :mod:`gnc_sym.fmu` calls the model through it;
- a **struct API** (:func:`struct_api_sources`, :func:`export_struct_api`) for a Function
  ``(in, p) -> out`` of scalar signals, in the style of acados' generated code:

  .. code-block:: c

      typedef struct { double N; double E; ... } <prefix>_in;
      typedef struct { double delta; } <prefix>_out;
      typedef struct { double Kp; ... } <prefix>_params;
      <prefix>_params <prefix>_params_default(void);
      int <prefix>_step(const <prefix>_in*, <prefix>_out*, const <prefix>_params*);

  ``make`` builds it and a C test program (``test_<prefix>``), which checks ``<prefix>_step``
  against values computed in Python, with ``-std=c99 -Wall -Wextra -Werror -pedantic``.

Reference: CasADi user guide, "Syntax for generated code" (https://web.casadi.org/docs/#generating-c-code);
acados' generated solver interface (one struct per model, ``<model>_acados_*`` symbols).
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from gnc_sym.errors import ParameterError
from gnc_sym.io import prepare_out_dir, write_text_atomic

__all__ = ["STRICT_CFLAGS", "casadi_sources", "call_layer_source", "struct_api_sources",
           "export_struct_api"]

#: Flags of the struct-API Makefile (the issue's contract): strict C99, every warning an error.
STRICT_CFLAGS = "-std=c99 -Wall -Wextra -Werror -pedantic -O2"

# CasADi's entry points keep f(arg, res, iw, w, mem) even where a buffer is unused (see
# gnc_sym.codegen): silence exactly -Wunused-parameter for the generated file.
_PREAMBLE = """\
/* Added by gnc_sym.cexport: CasADi's entry points keep the standard signature
   f(arg, res, iw, w, mem) even where a function does not use every buffer. */
#if defined(__GNUC__)
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif
"""


def _check_ident(name, what="prefix"):
    if not (isinstance(name, str) and name.isidentifier() and name.isascii()):
        raise ParameterError(what, "must be a C identifier (letters, digits, _)", name)
    return name


def casadi_sources(funcs, name):
    """CasADi-generated C of ``funcs`` as text: ``(source, header)`` of ``<name>.c``/``<name>.h``.

    ``casadi.CodeGenerator(name, {"with_header": True, "casadi_real": "double"})``; each Function
    becomes ``int <fname>(const double** arg, double** res, casadi_int* iw, double* w, int mem)``
    (plus ``<fname>_work``, ``_n_in``, ...), every other symbol is ``static``. The source starts
    with a pragma that silences ``-Wunused-parameter`` for that file only.
    """
    _check_ident(name, "name")
    cg = ca.CodeGenerator(name, {"with_header": True, "casadi_real": "double"})
    for f in funcs:
        cg.add(f)
    with tempfile.TemporaryDirectory(prefix="gnc_sym_cexport_") as tmp:
        cg.generate(tmp + "/")
        src = (Path(tmp) / f"{name}.c").read_text()
        hdr = (Path(tmp) / f"{name}.h").read_text()
    return _PREAMBLE + src, hdr


def call_layer_source(funcs, casadi_header, header_name):
    """C of ``int <fname>_call(const double** arg, double** res)`` for each Function (no malloc).

    Each wrapper declares ``arg``/``res`` pointer arrays and the ``iw``/``w`` work vectors on the
    stack, with the sizes CasADi reports (``sz_arg``, ``sz_res``, ``sz_iw``, ``sz_w``), copies the
    caller's ``n_in`` input and ``n_out`` output pointers and calls the CasADi function with
    ``mem = 0`` (SX Functions keep no memory). Returns ``(header, source)`` of the layer;
    ``header_name`` is the name the source includes for its own prototypes.
    """
    protos, bodies = [], []
    for f in funcs:
        n = f.name()
        protos.append(f"int {n}_call(const double** arg, double** res);")
        sz = [max(1, int(v)) for v in (f.sz_arg(), f.sz_res(), f.sz_iw(), f.sz_w())]
        lines = [
            f"int {n}_call(const double** arg, double** res) {{",
            f"  const double* a[{sz[0]}];",
            f"  double* r[{sz[1]}];",
            f"  casadi_int iw[{sz[2]}];",
            f"  double w[{sz[3]}];",
            "  int i;",
            f"  for (i = 0; i < {sz[0]}; ++i) a[i] = 0;",
            f"  for (i = 0; i < {sz[1]}; ++i) r[i] = 0;",
            f"  for (i = 0; i < {f.n_in()}; ++i) a[i] = arg[i];",
            f"  for (i = 0; i < {f.n_out()}; ++i) r[i] = res[i];",
            "  (void)iw; (void)w;",
            f"  return {n}(a, r, iw, w, 0);",
            "}",
        ]
        bodies.append("\n".join(lines))
    guard = header_name.replace(".", "_").upper()
    header = "\n".join([f"#ifndef {guard}", f"#define {guard}",
                        "/* Generated by gnc_sym.cexport: no-malloc call layer over CasADi's C. */",
                        *protos, "#endif", ""])
    source = "\n".join(["/* Generated by gnc_sym.cexport: no-malloc call layer over CasADi's C. */",
                        f'#include "{casadi_header}"', f'#include "{header_name}"', "",
                        "\n\n".join(bodies), ""])
    return header, source


def _c_double(v):
    v = float(v)
    if not np.isfinite(v):
        raise ParameterError("value", "must be finite", v)
    return repr(v)


def _field_comment(doc, unit):
    text = " ".join(x for x in (doc, f"[{unit}]" if unit else "") if x)
    return f" /* {text.replace('*/', '* /')} */" if text else ""


def struct_api_sources(prefix, func, inputs, outputs, params, checks=None):
    """Sources of the struct API of ``func(in, p) -> out`` (see the module text).

    Parameters
    ----------
    prefix : str
        C identifier prefixing every symbol (``<prefix>_step``, ``<prefix>_in``, ...).
    func : casadi.Function
        Two inputs (dense vectors ``in`` of len(inputs), ``p`` of len(params)) and one output
        (dense vector of len(outputs)).
    inputs, outputs : list of (name, unit, doc)
        Field names of ``<prefix>_in`` and ``<prefix>_out``, in the order of the vectors.
    params : list of (name, default, unit, doc)
        Fields of ``<prefix>_params``; ``<prefix>_params_default()`` returns the defaults.
    checks : list of (in_values, param_values, out_values), optional
        Cases for ``test_<prefix>.c``: the program calls ``<prefix>_step`` on each and fails
        unless every output is within 1e-12 (absolute and relative) of the value given.

    Returns
    -------
    dict of file name -> text: ``<prefix>_casadi.c/.h`` (CasADi's C, function ``<prefix>_eval``
    underneath), ``<prefix>_api.h``, ``<prefix>_api.c``, ``test_<prefix>.c`` and ``Makefile``
    (file names distinct from :func:`gnc_sym.codegen.export_standalone`'s ``<prefix>.c/.h``, and
    no symbol in common with it, so both link into one program).
    """
    _check_ident(prefix)
    for group, what in ((inputs, "inputs"), (outputs, "outputs"), (params, "params")):
        for item in group:
            _check_ident(item[0], what)
    names = [i[0] for i in inputs] + [o[0] for o in outputs] + [p[0] for p in params]
    if len(set(i[0] for i in inputs)) != len(inputs) or len(set(o[0] for o in outputs)) != len(outputs) \
            or len(set(p[0] for p in params)) != len(params):
        raise ParameterError("names", "fields of one struct must be distinct", names)
    if func.n_in() != 2 or func.n_out() != 1 or func.nnz_in(0) != len(inputs) \
            or func.nnz_in(1) != len(params) or func.nnz_out(0) != len(outputs):
        raise ParameterError("func", f"must be (in[{len(inputs)}], p[{len(params)}]) -> "
                                     f"out[{len(outputs)}]", str(func))
    ev = ca.Function(f"{prefix}_eval", [func.sx_in(0), func.sx_in(1)],
                     [ca.densify(func.call([func.sx_in(0), func.sx_in(1)])[0])],
                     ["in", "p"], ["out"])
    csrc, chdr = casadi_sources([ev], f"{prefix}_casadi")
    sz = [max(1, int(v)) for v in (ev.sz_arg(), ev.sz_res(), ev.sz_iw(), ev.sz_w())]
    ni, no, npar = len(inputs), len(outputs), len(params)
    P = prefix
    guard = f"{P.upper()}_API_H"

    def struct(name, fields):
        body = [f"  double {f[0]};{_field_comment(f[-1], f[-2])}" for f in fields] or ["  double unused_;"]
        return [f"typedef struct {{", *body, f"}} {P}_{name};"]

    header = [
        f"/* {P}: struct API generated by gnc_sym.cexport (C99, no malloc, re-entrant).",
        f"   {P}_step evaluates the CasADi function {P}_eval ({P}_casadi.h) on named fields. */",
        f"#ifndef {guard}", f"#define {guard}", "",
        *struct("in", inputs), "", *struct("out", outputs), "", *struct("params", params), "",
        f"/* The parameters' default values. */",
        f"{P}_params {P}_params_default(void);",
        f"/* out = f(in, params); returns 0 on success, 1 on a NULL argument or a failed evaluation. */",
        f"int {P}_step(const {P}_in* in, {P}_out* out, const {P}_params* params);",
        "", f"#endif /* {guard} */", "",
    ]
    defaults = [f"  p.{p[0]} = {_c_double(p[1])};" for p in params] or ["  p.unused_ = 0.0;"]
    source = [
        f"/* {P}: struct API generated by gnc_sym.cexport. */",
        f'#include "{P}_api.h"', f'#include "{P}_casadi.h"', "",
        f"{P}_params {P}_params_default(void) {{", f"  {P}_params p;", *defaults, "  return p;",
        "}", "",
        f"int {P}_step(const {P}_in* in, {P}_out* out, const {P}_params* params) {{",
        f"  double x[{max(ni, 1)}], pv[{max(npar, 1)}], y[{max(no, 1)}];",
        f"  const double* a[{sz[0]}];", f"  double* r[{sz[1]}];",
        f"  casadi_int iw[{sz[2]}];", f"  double w[{sz[3]}];", "  int i;",
        "  if (!in || !out || !params) return 1;",
        *[f"  x[{k}] = in->{f[0]};" for k, f in enumerate(inputs)],
        *[f"  pv[{k}] = params->{f[0]};" for k, f in enumerate(params)],
        f"  for (i = 0; i < {sz[0]}; ++i) a[i] = 0;",
        f"  for (i = 0; i < {sz[1]}; ++i) r[i] = 0;",
        "  a[0] = x; a[1] = pv; r[0] = y;",
        "  (void)iw; (void)w;",
        f"  if ({P}_eval(a, r, iw, w, 0)) return 1;",
        *[f"  out->{f[0]} = y[{k}];" for k, f in enumerate(outputs)],
        "  return 0;", "}", "",
    ]
    test = [
        f"/* test_{P}: {P}_step against values computed in Python by gnc_sym (exit 0 = all agree). */",
        "#include <math.h>", "#include <stdio.h>", f'#include "{P}_api.h"', "",
        "static int close_to(double got, double want) {",
        "  return fabs(got - want) <= 1e-12 * (1.0 + fabs(want));", "}", "",
        "int main(void) {", f"  {P}_in in;", f"  {P}_out out;",
        f"  {P}_params p = {P}_params_default();", "  int failures = 0;",
    ]
    for k, (vin, vpar, vout) in enumerate(checks or []):
        test.append(f"  /* case {k} */")
        test += [f"  in.{f[0]} = {_c_double(v)};" for f, v in zip(inputs, vin)]
        test.append(f"  p = {P}_params_default();")
        test += [f"  p.{f[0]} = {_c_double(v)};" for f, v in zip(params, vpar)]
        test.append(f"  if ({P}_step(&in, &out, &p)) {{ printf(\"case {k}: step failed\\n\"); ++failures; }}")
        for f, v in zip(outputs, vout):
            test.append(f"  if (!close_to(out.{f[0]}, {_c_double(v)})) {{ printf(\"case {k}: {f[0]} = %.17g, "
                        f"want %.17g\\n\", out.{f[0]}, {_c_double(v)}); ++failures; }}")
    test += [f"  if ({P}_step(0, &out, &p) != 1) {{ printf(\"NULL input accepted\\n\"); ++failures; }}",
             f"  printf(\"{P}: {len(checks or [])} cases, %d failures\\n\", failures);",
             "  return failures != 0;", "}", ""]
    makefile = "\n".join([
        f"# Generated by gnc_sym.cexport: struct API of {P}",
        f"CFLAGS = {STRICT_CFLAGS}", "LDLIBS = -lm", "",
        f"all: test_{P}", "",
        f"test_{P}: test_{P}.c {P}_api.c {P}_api.h {P}_casadi.c {P}_casadi.h",
        f"\t$(CC) $(CFLAGS) -o test_{P} test_{P}.c {P}_api.c {P}_casadi.c $(LDLIBS)", "",
        f"check: test_{P}", f"\t./test_{P}", "",
        f"clean:\n\trm -f test_{P}", "", ".PHONY: all check clean", ""])
    return {f"{P}_casadi.c": csrc, f"{P}_casadi.h": chdr, f"{P}_api.h": "\n".join(header),
            f"{P}_api.c": "\n".join(source), f"test_{P}.c": "\n".join(test), "Makefile": makefile}


def export_struct_api(out_dir, prefix, func, inputs, outputs, params, checks=None, force=False):
    """Write :func:`struct_api_sources` into ``out_dir`` (``make -C out_dir check`` runs the test).

    Refuses, before any work (:func:`gnc_sym.io.prepare_out_dir`), a non-empty ``out_dir``
    without ``force`` and an ``out_dir`` that is a file (:class:`OutputExistsError`), and a
    missing parent folder (:class:`ParameterError`); each file is written whole or not at all
    (:func:`gnc_sym.io.write_text_atomic`: a temporary name in the folder, then moved into
    place), with the permissions any new file gets (0644 under the usual umask).

    Returns
    -------
    list of str: the files written.
    """
    out = Path(out_dir)
    if not out.parent.is_dir():
        raise ParameterError("out", "folder must exist", str(out.parent))
    prepare_out_dir(out, force=force, create=False)
    files = struct_api_sources(prefix, func, inputs, outputs, params, checks)
    out.mkdir(exist_ok=True)
    written = []
    for name, text in files.items():
        write_text_atomic(out / name, text, force=True)
        written.append(str(out / name))
    return written
