"""Tests of gnc_sym.codegen: compiled C equals the VM, caching, VM fallback, standalone export."""

import ctypes
import math
import shutil
import subprocess
import warnings

import casadi as ca
import numpy as np
import os

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from gnc_sym import codegen
from gnc_sym.errors import OutputExistsError

needs_cc = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")
needs_make = pytest.mark.skipif(shutil.which("make") is None, reason="no make")


pytestmark = pytest.mark.usefixtures("private_cache")


def demo_function(name="demo"):
    x = ca.SX.sym("x")
    y = ca.SX.sym("y")
    v = ca.SX.sym("v", 3)
    out = ca.sin(x) * y + ca.atan2(x, y)
    vec = ca.vertcat(ca.exp(-v[0] ** 2) * y, ca.fmin(v[1], x), ca.if_else(v[2] > 0, v[2], x * y))
    return ca.Function(name, [x, y, v], [out, vec], ["x", "y", "v"], ["r", "s"])


@pytest.fixture(scope="module")
def compiled(cache):
    mp = pytest.MonkeyPatch()
    mp.setenv("GNC_SYM_CACHE", str(cache))
    try:
        f = demo_function("demo_hyp")
        yield f, codegen.compile_function(f)
    finally:
        mp.undo()


finite = st.floats(-50, 50, allow_nan=False, allow_infinity=False)


@needs_cc
@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(x=finite, y=finite, v=st.lists(finite, min_size=3, max_size=3))
def test_generated_c_equals_vm(compiled, x, y, v):
    f, g = compiled
    for a, b in zip(f(x, y, v), g(x, y, v)):
        a, b = np.asarray(a), np.asarray(b)
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-300)


@needs_cc
def test_compiled_is_external_and_matches_hand_value(compiled):
    f, g = compiled
    assert g.is_a("External")
    r, s = g(0.3, -1.2, [0.5, 2.0, -1.0])
    expected = math.sin(0.3) * -1.2 + math.atan2(0.3, -1.2)
    assert float(r) == pytest.approx(expected, rel=1e-14)
    np.testing.assert_allclose(np.asarray(s).ravel(),
                               [math.exp(-0.25) * -1.2, 0.3, 0.3 * -1.2], rtol=1e-14)


@needs_cc
def test_second_compile_is_cache_hit(tmp_path, monkeypatch):
    monkeypatch.setenv("GNC_SYM_CACHE", str(tmp_path / "fresh"))
    f = demo_function("demo_cache")
    before = codegen.stats().compiles
    g1 = codegen.compile_function(f)
    assert codegen.last_compile_was_cache_hit() is False
    assert codegen.stats().compiles == before + 1
    g2 = codegen.compile_function(f)
    assert codegen.last_compile_was_cache_hit() is True
    assert codegen.stats().compiles == before + 1
    libs = list((tmp_path / "fresh").glob("*.so"))
    assert len(libs) == 1 and not list((tmp_path / "fresh").glob("*.tmp"))
    assert float(g1(1, 2, [0, 0, 0])[0]) == float(g2(1, 2, [0, 0, 0])[0])
    # different flags are a different library
    codegen.compile_function(f, flags=["-O1"])
    assert codegen.last_compile_was_cache_hit() is False
    assert len(list((tmp_path / "fresh").glob("*.so"))) == 2


def test_cache_dir_follows_xdg(tmp_path, monkeypatch):
    monkeypatch.delenv("GNC_SYM_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert codegen.cache_dir() == tmp_path / "gnc_sym"
    assert (tmp_path / "gnc_sym").is_dir()


def test_missing_compiler_falls_back_to_vm_and_warns_once(monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/bin/no-such-cc")
    monkeypatch.setattr(codegen, "_fallback_warned", False)
    f = demo_function("demo_fallback")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        g1 = codegen.compile_function(f)
        g2 = codegen.compile_function(f)
    fallback = [w for w in caught if issubclass(w.category, codegen.CodegenFallbackWarning)]
    assert len(fallback) == 1
    assert "no-such-cc" in str(fallback[0].message)
    assert g1 is f and g2 is f
    assert float(g1(0.3, -1.2, [0, 0, 0])[0]) == pytest.approx(
        math.sin(0.3) * -1.2 + math.atan2(0.3, -1.2), rel=1e-15)


def test_find_compiler_respects_cc(monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    assert codegen.find_compiler() is None
    if shutil.which("gcc"):
        monkeypatch.setenv("CC", "gcc -O0")
        cmd = codegen.find_compiler()
        assert cmd[0] == shutil.which("gcc") and cmd[1:] == ["-O0"]


@needs_cc
@needs_make
def test_standalone_export_builds_with_werror_and_prints_python_values(tmp_path):
    x = ca.SX.sym("x")
    y = ca.SX.sym("y")
    f = ca.Function("sinxy", [x, y], [ca.sin(x) * y + ca.atan2(x, y), ca.vertcat(x * y, x - y)],
                    ["x", "y"], ["r", "s"])
    out = tmp_path / "export"
    src = codegen.example_main_source(f, "demo", ["x", "y"])
    codegen.export_standalone(f, out, "demo", src)
    assert sorted(p.name for p in out.iterdir()) == ["Makefile", "demo.c", "demo.h", "example.c"]
    makefile = (out / "Makefile").read_text()
    assert "-std=c99 -Wall -Wextra -Werror" in makefile and "-Wno" not in makefile
    build = subprocess.run(["make", "-C", str(out)], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    assert "warning" not in build.stderr
    for args in ([0.3, -1.2], [2.5, 0.7], [-1e-3, 4.0]):
        run = subprocess.run([str(out / "example"), *map(repr, args)], capture_output=True,
                             text=True, check=True)
        printed = [float(s) for s in run.stdout.split()]
        expected = np.concatenate([np.asarray(v).ravel(order="F") for v in f(*args)])
        np.testing.assert_allclose(printed, expected, rtol=1e-12, atol=1e-15)
    bad = subprocess.run([str(out / "example"), "1"], capture_output=True, text=True)
    assert bad.returncode != 0 and "usage" in bad.stderr


@needs_cc
def test_exported_source_compiles_with_plain_command_line(tmp_path):
    """The contract's command, without the Makefile: cc -std=c99 -Wall -Wextra -Werror."""
    f = demo_function("demo_plain")
    src = codegen.example_main_source(f, "plain", ["x", "y", "v0", "v1", "v2"])
    out = codegen.export_standalone(f, tmp_path / "p", "plain", src)
    cc = codegen.find_compiler()
    build = subprocess.run([*cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-o", "ex",
                            "example.c", "plain.c", "-lm"], cwd=out, capture_output=True,
                           text=True)
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(out / "ex"), "0.3", "-1.2", "0.5", "2", "-1"], capture_output=True,
                         text=True, check=True)
    expected = np.concatenate([np.asarray(v).ravel() for v in f(0.3, -1.2, [0.5, 2, -1])])
    np.testing.assert_allclose([float(s) for s in run.stdout.split()], expected, rtol=1e-12)


def test_export_refuses_non_empty_folder_without_force(tmp_path):
    f = demo_function("demo_refuse")
    out = tmp_path / "busy"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(OutputExistsError) as err:
        codegen.export_standalone(f, out, "demo", "int main(void) { return 0; }\n")
    msg = str(err.value)
    assert str(out) in msg and "pass force=True" in msg and "\n" not in msg
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    codegen.export_standalone(f, out, "demo", "int main(void) { return 0; }\n", force=True)
    assert (out / "notes.txt").read_text() == "keep me"
    assert (out / "demo.c").exists()


def test_example_main_source_checks_argument_count():
    f = demo_function("demo_args")
    with pytest.raises(ValueError):
        codegen.example_main_source(f, "demo", ["x", "y", "v0"])  # v only partly covered


@needs_cc
def test_library_helpers_are_static_and_the_numbers_unchanged():
    """CasADi's runtime helpers (here casadi_sq and casadi_sign) are compiled ``static inline``
    into the cached library (not exported: no PLT call per use) and the DEFAULT_FLAGS build gives
    the same bits as a plain -O2 build with CasADi's default options, on values where the sign,
    the square, sin/cos of one argument and floor all matter."""
    x = ca.SX.sym("x", 3)
    y = ca.vertcat(ca.sign(x[0]) * x[1] ** 2, ca.sin(x[2]) * ca.cos(x[2]) + ca.floor(x[0]),
                   ca.cos(x[2] + x[1]) - ca.sin(x[2] + x[1]) ** 2)
    f = ca.Function("helpers_fast", [x], [y], ["x"], ["y"])
    lib = codegen.build_library([f], name="gnc_helpers_fast")
    handle = ctypes.CDLL(str(lib))
    assert hasattr(handle, "helpers_fast")
    if "static_aux" in codegen.library_options():
        assert not hasattr(handle, "gnc_helpers_fast_sq")
        assert not hasattr(handle, "gnc_helpers_fast_sign")
    g = ca.Function("helpers_plain", [x], [y], ["x"], ["y"])
    plain = codegen.build_library([g], name="gnc_helpers_plain", flags=["-O2"],
                                  options={"static_aux": False, "inline_aux": False}
                                  if "static_aux" in codegen.library_options() else None)
    assert hasattr(ctypes.CDLL(str(plain)), "gnc_helpers_plain_sq")   # exported by default
    fast = ca.external("helpers_fast", str(lib))
    slow = ca.external("helpers_plain", str(plain))
    rng = np.random.default_rng(7)
    for v in rng.uniform(-40, 40, size=(200, 3)).tolist() + [[0.0, -0.0, 1e300], [-3.5, 2, -0.0]]:
        a, b = np.array(fast(v)).ravel(), np.array(slow(v)).ravel()
        assert a.tobytes() == b.tobytes()
        exact = [np.sign(v[0]) * v[1] ** 2, math.sin(v[2]) * math.cos(v[2]) + math.floor(v[0]),
                 math.cos(v[2] + v[1]) - math.sin(v[2] + v[1]) ** 2]
        np.testing.assert_allclose(a, exact, rtol=1e-12, atol=1e-12)


def test_pair_sin_cos_moves_the_partner_next_to_the_first_call_only_when_safe():
    src = "\n".join([
        "static int casadi_f0(const casadi_real** arg) {",
        "  a04=cos(a03);",
        "  a05=(a04*a04);",
        "  a06=sin(a03);",          # a03 untouched since cos(a03): paired
        "  a08=sin(a07);",
        "  a07=(a07+a05);",         # a07 reassigned: its cos below is another value
        "  a09=cos(a07);",
        "  a01=cos(a01);",          # overwrites its own argument: no partner possible
        "  a02=sin(a01);",
        "}",
        "static int casadi_f1(const casadi_real** arg) {",
        "  a10=sin(a03);",          # another function's a03: not paired with f0's
        "}"])
    out = codegen.pair_sin_cos(src).split("\n")
    assert out[1:4] == ["  a04=cos(a03);", "  casadi_real a03_sin1=sin(a03);", "  a05=(a04*a04);"]
    assert out[4] == "  a06=a03_sin1;"
    assert "  a09=cos(a07);" in out and "  a02=sin(a01);" in out and "  a10=sin(a03);" in out
    assert len(out) == len(src.split("\n")) + 1
    assert codegen.pair_sin_cos("int f(void) {\n  a1=sin(a0);\n}") == "int f(void) {\n  a1=sin(a0);\n}"


@pytest.mark.skipif(codegen.find_compiler() is None, reason="needs a C compiler")
def test_a_second_build_of_the_same_function_finds_its_library_without_generating_c(
        monkeypatch, tmp_path):
    """The pre-key index: same Function, flags and package -> the verified library, no C text
    generated; a damaged index or a different Function goes the long way (and is right)."""
    monkeypatch.setenv("GNC_SYM_CACHE", str(tmp_path))
    x = ca.SX.sym("x")
    f = ca.Function("sq1", [x], [x * x + 1.0])
    lib = codegen.build_library([f], name="gnc_idx")
    calls = []
    real = codegen._generate
    monkeypatch.setattr(codegen, "_generate", lambda *a, **k: calls.append(1) or real(*a, **k))
    assert codegen.build_library([f], name="gnc_idx") == lib and calls == []
    assert float(ca.external("sq1", str(lib))(3.0)) == 10.0          # 3^2 + 1 by hand
    # an index naming a key that is not there, or unreadable: generated again, same library
    (idx,) = (tmp_path / "index").glob("gnc_idx_*.json")
    for bad in ('{"prekey": "x", "key": "' + "0" * 64 + '"}', "not json", '{"key": 5}'):
        idx.write_text(bad)
        assert codegen.build_library([f], name="gnc_idx") == lib
    assert len(calls) == 3
    # another expression: another pre-key, another library with its own value
    g = ca.Function("sq1", [x], [x * x + 2.0])
    lib_g = codegen.build_library([g], name="gnc_idx")
    assert lib_g != lib and float(ca.external("sq1", str(lib_g))(3.0)) == 11.0
    # the library itself damaged (a new file put in its place: the checked one is mapped in this
    # process): the index is not trusted past verify_library, the C is generated, a rebuild
    h = ca.Function("sq1", [x], [x * x + 3.0])
    lib_h = codegen.build_library([h], name="gnc_idx")
    bad = tmp_path / "bad.so"
    data = lib_h.read_bytes()
    bad.write_bytes(data[:-1] + bytes([data[-1] ^ 0xFF]))     # one bit pattern flipped
    os.replace(bad, lib_h)
    with pytest.warns(codegen.CacheRebuildWarning):
        lib_h2 = codegen.build_library([h], name="gnc_idx")
    assert len(calls) == 6 and float(ca.external("sq1", str(lib_h2))(3.0)) == 12.0
