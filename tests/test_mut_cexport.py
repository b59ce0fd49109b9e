"""gnc_sym.cexport against independent values: gcc compiles the exported C (strict C99, with the
address and undefined-behaviour sanitizers, so a work array one entry too small is an error),
a driver written here calls it, and its numbers are compared with CasADi's VM evaluation of the
same Function; the refusals' exact one-line messages; the files on disk.

One gcc run builds one program from three exports (two struct APIs and a call layer: their
symbols are prefixed, so they link together), to keep the file cheap.
"""
import math
import os
import shutil
import stat
import subprocess

import casadi as ca
import numpy as np
import pytest

from gnc_sym import cexport
from gnc_sym.errors import OutputExistsError, ParameterError

gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
SAN = ["-O0", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
       "-fno-omit-frame-pointer"]

INPUTS = [("a", "m", "the first input"), ("b", "", "")]
OUTPUTS = [("y1", "rad", "k L(a, b) + sin b"), ("y2", "s", "closes */ a comment")]
PARAMS = [("k", 0.1, "1/s", "gain"), ("c", -2.5, "", "offset")]


def _two_by_two():
    """y = (k L(a, b) + S(b), c a b - k) with L a bilinear interpolant of the plane 2a + 3b + 1
    (so L = 2a + 3b + 1 everywhere, extrapolated too) and S(b) = sin b an MX Function never inlined: each
    output reads both inputs and both parameters differently, so a swapped field or index
    changes a number; L and S are call nodes in the SX graph, so the generated C uses the iw
    (L) and w (S, more than iw's size) work vectors: a pure SX expression needs neither, and a
    work array of the wrong size would go unseen."""
    a, p = ca.SX.sym("a", 2), ca.SX.sym("p", 2)
    grid = [-1.0, 0.0, 1.0, 2.0]
    # a plane 2a + 3b + 1 on a 4 x 4 grid (values with the first coordinate fastest)
    L = ca.interpolant("tw_line", "linear", [grid, grid],
                       [2 * ga + 3 * gb + 1 for gb in grid for ga in grid])
    u = ca.MX.sym("u")
    S = ca.Function("tw_sin", [u], [ca.sum1(ca.sin(ca.repmat(u, 8, 1))) / 8],
                    {"never_inline": True})     # sin u through a vector of 8 in w
    return ca.Function("tw_law", [a, p], [ca.vertcat(p[0] * L(a) + S(a[1]),
                                                     p[1] * a[0] * a[1] - p[0])])


def _nothing_out():
    """One input, no parameters and no outputs (the output struct's placeholder)."""
    return ca.Function("non_law", [ca.SX.sym("a", 1), ca.SX.sym("p", 0, 1)], [ca.SX(0, 1)])


def _nothing_in():
    """No inputs, no parameters, one constant output (the placeholder fields and arrays)."""
    e = ca.SX(0, 1)
    return ca.Function("nil_law", [ca.SX.sym("a", 0, 1), ca.SX.sym("p", 0, 1)],
                       [ca.vertcat(ca.SX(1.25)) + 0 * ca.sum1(e)])


def _three_in_two_out():
    """A Function of three inputs (one a vector) and two outputs for the call layer."""
    x, y, z = ca.SX.sym("x"), ca.SX.sym("y", 2), ca.SX.sym("z")
    return ca.Function("gcl", [x, y, z], [x * ca.sin(y[0]) + z,
                                          ca.vertcat(y[1] * z, x - y[0], ca.exp(z))])


def _five_in_three_out():
    """Five inputs, three outputs and a work vector of two: smaller than the pointer arrays, so
    an array sized by the wrong one of CasADi's sizes overflows (the sanitizer stops)."""
    x = [ca.SX.sym(f"x{k}") for k in range(5)]
    return ca.Function("gcm", x, [x[0] + x[4], x[1], x[2] * x[3]])


def _mx_with_work():
    """An MX Function whose vectors live in w (its iw is empty): u . sin(u) for u in R^3."""
    u = ca.MX.sym("u", 3)
    return ca.Function("gcw", [u], [ca.dot(u, ca.sin(u))])


def _one_call():
    """y = k S(b)[0], S = (sin, cos, 2u, u², u + 1) a never-inlined MX Function: a call node of
    five outputs, so the pointer array of results is longer than that of arguments and than
    the outputs while iw is empty (an array sized by another of CasADi's sizes is too short
    for r)."""
    b, p = ca.SX.sym("b", 1), ca.SX.sym("p", 1)
    u = ca.MX.sym("u")
    S = ca.Function("sw_sin", [u], [ca.sin(u), ca.cos(u), 2 * u, u * u, u + 1],
                    {"never_inline": True})
    return ca.Function("sw_law", [b, p], [p[0] * S(b)[0]])


DRIVER = r"""
#include <stdio.h>
#include "tw_api.h"
#include "nil_api.h"
#include "sw_api.h"
#include "non_api.h"
#include "gcl_call.h"
int main(void) {
  tw_in in; tw_out out; tw_params p = tw_params_default();
  nil_in nin; nil_out nout; nil_params np = nil_params_default();
  const double x = 0.3, y[2] = {0.9, -1.7}, z = 0.45;
  const double* arg[5]; double r0, r1[3], q[3]; double* res[3]; int i;
  const double v[5] = {1.5, -2.0, 3.0, 0.25, -0.125}, y3[3] = {0.5, -1.25, 2.0};
  printf("%.17g %.17g\n", p.k, p.c);
  in.a = 0.7; in.b = -1.3;
  printf("%d\n", tw_step(&in, &out, &p));
  printf("%.17g %.17g\n", out.y1, out.y2);
  p.k = 2.0; p.c = 0.5; in.a = -3.0; in.b = 0.25;
  printf("%d\n", tw_step(&in, &out, &p));
  printf("%.17g %.17g\n", out.y1, out.y2);
  printf("%d %d %d\n", tw_step(0, &out, &p), tw_step(&in, 0, &p), tw_step(&in, &out, 0));
  nin.unused_ = 0.0; np.unused_ = 0.0;
  i = nil_step(&nin, &nout, &np);   /* before the printf: its arguments' order is unspecified */
  printf("%d %.17g\n", i, nout.out0);
  arg[0] = &x; arg[1] = y; arg[2] = &z; res[0] = &r0; res[1] = r1;
  printf("%d\n", gcl_call(arg, res));
  printf("%.17g %.17g %.17g %.17g\n", r0, r1[0], r1[1], r1[2]);
  for (i = 0; i < 5; ++i) arg[i] = &v[i];
  res[0] = &q[0]; res[1] = &q[1]; res[2] = &q[2];
  printf("%d\n", gcm_call(arg, res));
  printf("%.17g %.17g %.17g\n", q[0], q[1], q[2]);
  arg[0] = y3; res[0] = &r0;
  printf("%d\n", gcw_call(arg, res));
  printf("%.17g\n", r0);
  {
    sw_in sin_; sw_out sout; sw_params sp = sw_params_default();
    sin_.b = 0.6;
    i = sw_step(&sin_, &sout, &sp);
    printf("%d %.17g\n", i, sout.y);
  }
  {
    const double bb = 0.6, kk = -1.5; double yy = 0.0;
    arg[0] = &bb; arg[1] = &kk; res[0] = &yy;
    i = sw_law_call(arg, res);       /* more result pointers than arguments (a call node) */
    printf("%d %.17g\n", i, yy);
  }
  {
    const double aa[2] = {0.7, -1.3}, pp[2] = {0.1, -2.5}; double tt[2];
    arg[0] = aa; arg[1] = pp; res[0] = tt;
    i = tw_law_call(arg, res);
    printf("%d %.17g %.17g\n", i, tt[0], tt[1]);
  }
  {
    non_in n0; non_out n1; non_params n2 = non_params_default();
    n0.a = 1.0; n1.unused_ = 0.0;
    printf("%d\n", non_step(&n0, &n1, &n2));
  }
  return 0;
}
"""


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """Export the three pieces, compile them with the driver in one gcc run, run it."""
    if shutil.which("gcc") is None:
        pytest.skip("needs gcc")
    root = tmp_path_factory.mktemp("cexport")
    tw = cexport.struct_api_sources("tw", _two_by_two(), INPUTS, OUTPUTS, PARAMS)
    nil = cexport.struct_api_sources("nil", _nothing_in(), [], [("out0", "", "")], [])
    sw = cexport.struct_api_sources("sw", _one_call(), [("b", "", "")], [("y", "", "")],
                                    [("k", -1.5, "", "")])
    non = cexport.struct_api_sources("non", _nothing_out(), [("a", "", "")], [], [])
    g, g5, gw, g1 = _three_in_two_out(), _five_in_three_out(), _mx_with_work(), _one_call()
    layer = [g, g5, gw, g1, _two_by_two()]           # the last two have call nodes (iw, w)
    csrc, chdr = cexport.casadi_sources(layer, "gcl_casadi")
    lh, ls = cexport.call_layer_source(layer, "gcl_casadi.h", "gcl_call.h")
    files = {**tw, **nil, **sw, **non, "gcl_casadi.c": csrc, "gcl_casadi.h": chdr, "gcl_call.h": lh,
             "gcl_call.c": ls, "driver.c": DRIVER}
    for name, text in files.items():
        if name not in ("Makefile",) and not name.startswith("test_"):
            (root / name).write_text(text)
    srcs = ["driver.c", "tw_api.c", "tw_casadi.c", "nil_api.c", "nil_casadi.c", "sw_api.c",
            "sw_casadi.c", "non_api.c", "non_casadi.c", "gcl_casadi.c", "gcl_call.c"]
    proc = subprocess.run(["gcc", *STRICT, *SAN, "-o", "drv", *srcs, "-lm"], cwd=root,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    run = subprocess.run(["./drv"], cwd=root, capture_output=True, text=True,
                         env=dict(os.environ, ASAN_OPTIONS="detect_leaks=0"))
    assert run.returncode == 0, run.stdout + run.stderr
    return {"tw": tw, "nil": nil, "out": run.stdout.split("\n"), "root": root,
            "csrc": csrc, "chdr": chdr, "lh": lh, "ls": ls}


def _floats(line):
    return [float(v) for v in line.split()]


@gcc
def test_struct_api_defaults_are_the_given_values_exactly(built):
    assert _floats(built["out"][0]) == [0.1, -2.5]


@gcc
def test_struct_api_step_equals_the_casadi_vm_by_name(built):
    f = _two_by_two()
    o = built["out"]
    assert o[1] == "0" and o[3] == "0"
    for line, a, p in ((o[2], [0.7, -1.3], [0.1, -2.5]), (o[4], [-3.0, 0.25], [2.0, 0.5])):
        want = np.array(f(a, p)).ravel()
        # and by hand: (k (2a + 3b + 1) + sin b, c a b - k)
        hand = [p[0] * (2 * a[0] + 3 * a[1] + 1) + math.sin(a[1]), p[1] * a[0] * a[1] - p[0]]
        np.testing.assert_allclose(_floats(line), want, rtol=1e-15, atol=0)
        np.testing.assert_allclose(_floats(line), hand, rtol=1e-14, atol=0)


@gcc
def test_struct_api_step_refuses_each_null_argument(built):
    assert built["out"][5] == "1 1 1"


@gcc
def test_struct_api_without_inputs_or_parameters(built):
    assert built["out"][6] == "0 1.25"
    hdr = built["nil"]["nil_api.h"].splitlines()
    assert hdr.count("  double unused_;") == 2      # nil_in and nil_params
    assert "  p.unused_ = 0.0;" in built["nil"]["nil_api.c"].splitlines()
    assert built["out"][16] == "0"                  # no outputs at all: a step that succeeds


@gcc
def test_struct_api_over_a_call_node(built):
    f = _one_call()
    assert f.sz_res() > f.sz_arg() > 1 and f.sz_iw() == 0
    i, y = built["out"][13].split()
    assert i == "0"
    np.testing.assert_allclose(float(y), [-1.5 * math.sin(0.6)], rtol=1e-14)
    np.testing.assert_allclose(float(y), float(f(0.6, -1.5)), rtol=1e-15)
    i, y = built["out"][14].split()                  # the same through the call layer
    assert i == "0"
    np.testing.assert_allclose(float(y), float(f(0.6, -1.5)), rtol=1e-15)


@gcc
def test_call_layer_over_call_nodes_equals_the_struct_api(built):
    i, *y = built["out"][15].split()
    assert i == "0" and [float(v) for v in y] == _floats(built["out"][2])


@gcc
def test_call_layer_equals_the_casadi_vm(built):
    o = built["out"]
    assert o[7] == "0"
    g = _three_in_two_out()
    r = g(0.3, [0.9, -1.7], 0.45)
    want = [float(r[0])] + list(np.array(r[1]).ravel())
    np.testing.assert_allclose(_floats(o[8]), want, rtol=1e-15, atol=0)
    hand = [0.3 * math.sin(0.9) + 0.45, -1.7 * 0.45, 0.3 - 0.9, math.exp(0.45)]
    np.testing.assert_allclose(_floats(o[8]), hand, rtol=1e-14, atol=0)
    assert o[9] == "0" and _floats(o[10]) == [1.5 - 0.125, -2.0, 0.75]   # exact in binary
    u = [0.5, -1.25, 2.0]
    assert o[11] == "0"
    np.testing.assert_allclose(_floats(o[12]), [sum(x * math.sin(x) for x in u)], rtol=1e-14)
    np.testing.assert_allclose(_floats(o[12]), [float(_mx_with_work()(u))], rtol=1e-15)


def test_call_layer_header_and_prototypes(built):
    h = built["lh"].splitlines()
    assert h[:2] == ["#ifndef GCL_CALL_H", "#define GCL_CALL_H"] and h[-1] == "#endif"
    assert "int gcl_call(const double** arg, double** res);" in h
    assert "int gcm_call(const double** arg, double** res);" in h
    s = built["ls"].splitlines()
    assert '#include "gcl_casadi.h"' in s and '#include "gcl_call.h"' in s
    assert "malloc(" not in built["ls"]


def test_casadi_sources_start_with_the_pragma_and_name_the_function(built):
    assert built["csrc"].startswith("/* Added by gnc_sym.cexport")
    head = built["csrc"].split("\n", 6)[:6]
    assert '#pragma GCC diagnostic ignored "-Wunused-parameter"' in head
    assert "int gcl(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, " \
           "int mem);" in built["chdr"]


def test_header_fields_carry_doc_and_unit_in_order(built):
    h = built["tw"]["tw_api.h"].splitlines()
    i = h.index("typedef struct {")
    assert h[i:i + 4] == ["typedef struct {", "  double a; /* the first input [m] */",
                          "  double b;", "} tw_in;"]
    assert h[i + 5:i + 9] == ["typedef struct {", "  double y1; /* k L(a, b) + sin b [rad] */",
                              "  double y2; /* closes * / a comment [s] */", "} tw_out;"]
    assert h[i + 10:i + 14] == ["typedef struct {", "  double k; /* gain [1/s] */",
                                "  double c; /* offset */", "} tw_params;"]
    assert h[2:4] == ["#ifndef TW_API_H", "#define TW_API_H"]
    assert "tw_params tw_params_default(void);" in h
    assert "int tw_step(const tw_in* in, tw_out* out, const tw_params* params);" in h


def test_file_names_and_makefile_flags(built):
    assert set(built["tw"]) == {"tw_casadi.c", "tw_casadi.h", "tw_api.h", "tw_api.c",
                                "test_tw.c", "Makefile"}
    mk = built["tw"]["Makefile"].splitlines()
    assert "CFLAGS = -std=c99 -Wall -Wextra -Werror -pedantic -O2" in mk   # the contract
    assert "\t$(CC) $(CFLAGS) -o test_tw test_tw.c tw_api.c tw_casadi.c $(LDLIBS)" in mk
    assert "LDLIBS = -lm" in mk and "check: test_tw" in mk and "\t./test_tw" in mk


@pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                    reason="needs make and cc")
def test_the_generated_test_program_passes_a_right_case_and_names_a_wrong_one(tmp_path):
    f = _two_by_two()
    right = ([0.7, -1.3], [0.1, -2.5], list(np.array(f([0.7, -1.3], [0.1, -2.5])).ravel()))
    # a case that sets one parameter only (the other keeps its default), one output off by 1e-9
    y = np.array(f([1.5, 0.5], [0.1, 4.0])).ravel()
    wrong = ([1.5, 0.5], [0.1, 4.0], [y[0], y[1] + 1e-9])
    old = os.umask(0o022)
    try:
        written = cexport.export_struct_api(tmp_path / "api", "tw", f, INPUTS, OUTPUTS, PARAMS,
                                            checks=[right, wrong])
    finally:
        os.umask(old)
    out = tmp_path / "api"
    names = ["tw_casadi.c", "tw_casadi.h", "tw_api.h", "tw_api.c", "test_tw.c", "Makefile"]
    assert written == [str(out / n) for n in names]
    assert sorted(p.name for p in out.iterdir()) == sorted(names)        # no temporary left
    assert all(stat.S_IMODE((out / n).stat().st_mode) == 0o644 for n in names)
    proc = subprocess.run(["make", "-s", "-C", str(out), "check"], capture_output=True, text=True)
    assert proc.returncode != 0
    lines = [x for x in proc.stdout.splitlines() if x.startswith(("case", "tw:", "NULL"))]
    assert len(lines) == 2 and lines[1] == "tw: 2 cases, 1 failures", proc.stdout + proc.stderr
    assert lines[0].startswith("case 1: y2 = ") and f"want {y[1] + 1e-9:.17g}" in lines[0]


# ------------------------------------------------------------------------------ refusals
def _refusal(call, *a, **k):
    with pytest.raises(ParameterError) as e:
        call(*a, **k)
    return str(e.value)


@pytest.mark.parametrize("prefix", ["9x", "a-b", "ψ", 7, ""])
def test_a_prefix_that_is_not_a_c_identifier_is_refused(prefix):
    msg = _refusal(cexport.struct_api_sources, prefix, _two_by_two(), INPUTS, OUTPUTS, PARAMS)
    assert msg == f"parameter 'prefix': must be a C identifier (letters, digits, _) (got {prefix!r})"


def test_casadi_sources_refuses_a_bad_name():
    assert _refusal(cexport.casadi_sources, [_two_by_two()], "x.y") == \
        "parameter 'name': must be a C identifier (letters, digits, _) (got 'x.y')"


@pytest.mark.parametrize("group, bad", [("inputs", ("a b", "", "")), ("outputs", ("é", "", "")),
                                        ("params", ("1k", 0.0, "", ""))])
def test_field_names_must_be_c_identifiers_named_by_group(group, bad):
    args = {"inputs": list(INPUTS), "outputs": list(OUTPUTS), "params": list(PARAMS)}
    args[group][1] = bad
    msg = _refusal(cexport.struct_api_sources, "tw", _two_by_two(), **args)
    assert msg == f"parameter '{group}': must be a C identifier (letters, digits, _) (got {bad[0]!r})"


@pytest.mark.parametrize("group", ["inputs", "outputs", "params"])
def test_fields_of_one_struct_must_be_distinct(group):
    args = {"inputs": list(INPUTS), "outputs": list(OUTPUTS), "params": list(PARAMS)}
    args[group][1] = (args[group][0][0],) + tuple(args[group][1][1:])
    names = [f[0] for g in ("inputs", "outputs", "params") for f in args[g]]
    msg = _refusal(cexport.struct_api_sources, "tw", _two_by_two(), **args)
    assert msg == f"parameter 'names': fields of one struct must be distinct (got {names!r})"


def test_one_name_in_two_structs_is_allowed():
    files = cexport.struct_api_sources("tw", _two_by_two(), [("a", "", ""), ("k", "", "")],
                                       [("a", "", ""), ("k", "", "")], PARAMS)
    assert "  out->k = y[1];" in files["tw_api.c"].splitlines()
    assert "  x[1] = in->k;" in files["tw_api.c"].splitlines()
    assert "  pv[1] = params->c;" in files["tw_api.c"].splitlines()


def _func(n_in_sizes, out_sizes):
    ins = [ca.SX.sym(f"i{k}", n) for k, n in enumerate(n_in_sizes)]
    s = sum((ca.sum1(v) for v in ins), ca.SX(0))
    return ca.Function("f", ins, [s * ca.SX.ones(n) for n in out_sizes])


@pytest.mark.parametrize("sizes", [((2, 2, 1), (2,)), ((2,), (2,)), ((2, 2), (2, 2)),
                                   ((3, 2), (2,)), ((1, 2), (2,)), ((2, 1), (2,)),
                                   ((2, 3), (2,)), ((2, 2), (3,)), ((2, 2), (1,)),
                                   ((2, 2), ())])
def test_the_function_must_be_in_p_to_out_of_the_field_counts(sizes):
    f = _func(*sizes)
    with pytest.raises(ParameterError) as e:
        cexport.struct_api_sources("tw", f, INPUTS, OUTPUTS, PARAMS)
    assert (e.value.name, e.value.rule, e.value.value) == \
        ("func", "must be (in[2], p[2]) -> out[2]", str(f))


def test_a_non_finite_default_or_check_value_is_refused():
    bad = [("k", math.inf, "", ""), PARAMS[1]]
    assert _refusal(cexport.struct_api_sources, "tw", _two_by_two(), INPUTS, OUTPUTS, bad) == \
        "parameter 'value': must be finite (got inf)"
    case = ([0.0, math.nan], [1.0, 1.0], [0.0, 0.0])
    assert _refusal(cexport.struct_api_sources, "tw", _two_by_two(), INPUTS, OUTPUTS, PARAMS,
                    [case]) == "parameter 'value': must be finite (got nan)"


def test_export_refusals_come_before_any_write(tmp_path):
    f = _two_by_two()
    out = tmp_path / "api"
    with pytest.raises(ParameterError):
        cexport.export_struct_api(out, "9x", f, INPUTS, OUTPUTS, PARAMS)
    assert not out.exists()
    missing = tmp_path / "no" / "api"
    assert _refusal(cexport.export_struct_api, missing, "tw", f, INPUTS, OUTPUTS, PARAMS) == \
        f"parameter 'out': folder must exist (got {str(tmp_path / 'no')!r})"
    afile = tmp_path / "afile"
    afile.write_text("mine")
    for force in (False, True):
        with pytest.raises(OutputExistsError) as e:
            cexport.export_struct_api(afile, "tw", f, INPUTS, OUTPUTS, PARAMS, force=force)
        assert str(e.value) == f"output '{afile}' is a file, not a folder"
    assert afile.read_text() == "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep")
    with pytest.raises(OutputExistsError) as e:
        cexport.export_struct_api(out, "tw", f, INPUTS, OUTPUTS, PARAMS)
    assert str(e.value) == f"output folder '{out}' is not empty; pass force=True to write into it"
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    cexport.export_struct_api(out, "tw", f, INPUTS, OUTPUTS, PARAMS, force=True)
    assert (out / "notes.txt").read_text() == "keep" and (out / "tw_api.h").is_file()
    # exported again with force: every file replaced (here the new default of k)
    cexport.export_struct_api(out, "tw", f, INPUTS, OUTPUTS, [("k", 0.75, "1/s", "gain"),
                                                              PARAMS[1]], force=True)
    assert "  p.k = 0.75;" in (out / "tw_api.c").read_text().splitlines()
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["notes.txt", "tw_casadi.c", "tw_casadi.h", "tw_api.h", "tw_api.c", "test_tw.c", "Makefile"])
    empty = tmp_path / "empty"
    empty.mkdir()
    assert len(cexport.export_struct_api(str(empty), "tw", f, INPUTS, OUTPUTS, PARAMS)) == 6
