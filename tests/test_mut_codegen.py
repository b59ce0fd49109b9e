"""Tests of gnc_sym.codegen written against its mutants (docs/testing.md, "Measured scores").

Independent values only: a hand-written C file compiled by the system compiler and called through
``ctypes`` (2 x + 1 by hand), the SHA-256 of the library's bytes by :mod:`hashlib`, the cache key
rebuilt from the recipe the docstring of :func:`gnc_sym.codegen.compile_source` states, ``flock``
from another process, and the file system after each call.
"""
from __future__ import annotations

import ctypes
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import casadi as ca
import pytest

from gnc_sym import codegen

needs_cc = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")

AFFINE_C = b"double affine(double x) { return 2.0 * x + 1.0; }\n"


def _affine(lib):
    fn = ctypes.CDLL(str(lib)).affine
    fn.restype, fn.argtypes = ctypes.c_double, [ctypes.c_double]
    return fn


def _key(source: bytes, compiler, flags) -> str:
    """The cache key as compile_source's docstring states it: sha256 of the source, the compiler
    command, the flags (with ``-fPIC -shared``) and casadi.__version__, each followed by NUL."""
    h = hashlib.sha256()
    for part in (source, " ".join(compiler).encode(), " ".join(flags).encode(),
                 ca.__version__.encode()):
        h.update(part + b"\0")
    return h.hexdigest()


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("GNC_SYM_CACHE", str(folder))
    return folder


# ------------------------------------------------------------------ compile_source and the digest

@needs_cc
def test_compile_source_names_the_library_by_the_documented_key_and_digest(cache):
    cc = codegen.find_compiler()
    before = (codegen.stats().compiles, codegen.stats().cache_hits)
    lib = codegen.compile_source(AFFINE_C.decode(), "gnc_affine", symbols=["affine"])
    key = _key(AFFINE_C, cc, [*codegen.DEFAULT_FLAGS, "-fPIC", "-shared"])
    assert lib == cache / f"gnc_affine_{key[:24]}.so"
    assert _affine(lib)(3.0) == 7.0 and _affine(lib)(-0.5) == 0.0      # 2 x + 1 by hand
    meta = json.loads((cache / (lib.name + ".sha256")).read_text())
    data = lib.read_bytes()
    assert data[:4] == b"\x7fELF"
    assert meta == {"sha256": hashlib.sha256(data).hexdigest(), "size": len(data), "key": key,
                    "symbols": ["affine"]}
    assert codegen.stats().compiles == before[0] + 1 and codegen.stats().cache_hits == before[1]
    assert codegen.last_compile_was_cache_hit() is False and codegen.stats().last_library == lib
    assert sorted(p.name for p in cache.iterdir()) == sorted([lib.name, lib.name + ".sha256"])
    # the same bytes again: a verified hit, nothing compiled
    assert codegen.compile_source(AFFINE_C, "gnc_affine", symbols=["affine"]) == lib
    assert codegen.stats().compiles == before[0] + 1 and codegen.stats().cache_hits == before[1] + 1
    assert codegen.last_compile_was_cache_hit() is True and codegen.stats().last_library == lib
    # other flags: another key, another library, the same numbers
    lib1 = codegen.compile_source(AFFINE_C, "gnc_affine", flags=["-O0"], symbols=["affine"])
    assert lib1.name == f"gnc_affine_{_key(AFFINE_C, cc, ['-O0', '-fPIC', '-shared'])[:24]}.so"
    assert _affine(lib1)(3.0) == 7.0


@needs_cc
def test_compile_source_refuses_a_library_without_its_symbols(cache):
    with pytest.raises(codegen.UnusableLibraryError, match="lacks symbol.*nosuch"):
        codegen.compile_source(AFFINE_C, "gnc_nosym", symbols=["affine", "nosuch"])
    assert not cache.exists() or not list(cache.glob("*.so")) and not list(cache.glob(".*"))


@needs_cc
def test_a_library_whose_digest_is_of_other_bytes_is_rebuilt(cache):
    lib = codegen.compile_source(AFFINE_C, "gnc_redo", symbols=["affine"])
    side = lib.with_name(lib.name + ".sha256")
    meta = json.loads(side.read_text())
    side.write_text(json.dumps({**meta, "sha256": "0" * 64}))
    with pytest.warns(codegen.CacheRebuildWarning, match="SHA-256 does not match"):
        again = codegen.compile_source(AFFINE_C, "gnc_redo", symbols=["affine"])
    assert again == lib and codegen.last_compile_was_cache_hit() is False
    assert json.loads(side.read_text())["sha256"] == hashlib.sha256(lib.read_bytes()).hexdigest()


OMP_C = b"""#include <omp.h>
int nthreads(void) {
  int n = 0;
#pragma omp parallel num_threads(2)
  {
#pragma omp master
    n = omp_get_num_threads();
  }
  return n;
}
"""


@needs_cc
def test_openmp_adds_the_flag_and_keeps_libgomp_loaded(cache, monkeypatch):
    monkeypatch.setenv("OMP_DYNAMIC", "false")
    lib = codegen.compile_source(OMP_C, "gnc_omp", openmp=True, symbols=["nthreads"])
    key = _key(OMP_C, codegen.find_compiler(),
               [*codegen.DEFAULT_FLAGS, "-fPIC", "-shared", "-fopenmp"])
    assert lib.name == f"gnc_omp_{key[:24]}.so"
    assert ctypes.CDLL(str(lib)).nthreads() == 2             # the parallel region ran on two
    assert codegen._LIBGOMP                         # loaded globally (casadi issue #2447)
    # without -fopenmp the pragma is ignored: one thread (omp_* resolved from the loaded libgomp)
    plain = codegen.compile_source(OMP_C, "gnc_omp", openmp=False, symbols=["nthreads"])
    assert plain != lib and ctypes.CDLL(str(plain)).nthreads() == 1


def test_compile_source_without_a_compiler_is_a_compile_error(monkeypatch, cache):
    monkeypatch.setattr(codegen, "find_compiler", lambda: None)
    with pytest.raises(codegen.CompileError, match="no C compiler"):
        codegen.compile_source(AFFINE_C, "gnc_none")


# ------------------------------------------------------------------------------ verify_library

@needs_cc
def test_verify_library_names_each_problem(cache):
    lib = codegen.compile_source(AFFINE_C, "gnc_ver", symbols=["affine"])
    key = json.loads(lib.with_name(lib.name + ".sha256").read_text())["key"]
    side = lib.with_name(lib.name + ".sha256")
    good = side.read_text()
    assert codegen.verify_library(lib, ["affine"], key) is None
    assert codegen.verify_library(lib, ["affine"]) is None                  # no key: not compared
    assert codegen.verify_library(lib, ["affine"], "f" * 64) == "digest of another build"
    assert codegen.verify_library(lib, ["other"], key) == "built for other functions"
    assert codegen.verify_library(lib, [], key) == "built for other functions"
    assert codegen.verify_library(cache / "missing.so", ["affine"]) == "library missing"
    meta = json.loads(good)
    for wrong in ({"size": meta["size"] + 1}, {"size": meta["size"] - 1}, {"sha256": "0" * 64},
                  {"sha256": "f" * 64}):               # digests on either side of the true one
        side.write_text(json.dumps({**meta, **wrong}))
        assert codegen.verify_library(lib, ["affine"], key) == "SHA-256 does not match", wrong
    side.write_text("[1, 2]")
    assert codegen.verify_library(lib, ["affine"], key) == "unreadable digest"
    side.write_text("{not json")
    assert codegen.verify_library(lib, ["affine"], key) == "unreadable digest"
    side.unlink()
    assert codegen.verify_library(lib, ["affine"], key) == "no digest beside it"
    # a digest that matches but symbols the library does not export: the ctypes check decides
    side.write_text(json.dumps({**meta, "symbols": ["affine", "absent"]}))
    assert codegen.verify_library(lib, ["affine", "absent"], key) == "lacks symbol(s) absent"


def test_looks_like_library_and_check_symbols(tmp_path):
    empty = tmp_path / "e.so"
    empty.write_bytes(b"")
    assert codegen._looks_like_library(empty) == "empty file"
    text = tmp_path / "t.so"
    text.write_bytes(b"\x7fELX rest")
    if sys.platform.startswith("linux"):
        assert codegen._looks_like_library(text) == "not an ELF shared library"
    elf = tmp_path / "f.so"
    elf.write_bytes(b"\x7fELF")
    assert codegen._looks_like_library(elf) is None
    assert codegen._check_symbols(text, []).startswith("does not load")


# ------------------------------------------------------------------------ the compile's failures

def _fake_cc(tmp_path, body):
    script = tmp_path / "fakecc.sh"
    script.write_text("#!/bin/sh\n" + body)
    script.chmod(0o755)
    return [str(script)]


def test_a_failing_compiler_gives_its_first_error_line_and_the_log(tmp_path, cache):
    cc = _fake_cc(tmp_path, 'echo "note: first" >&2\necho "x.c:1: Error: " "$(printf %0300d 0)" >&2\n'
                            'exit 3\n')
    cc = [*cc, "-DGNC=1"]                                  # named by its program, not its flag
    with pytest.raises(codegen.CompileError) as err:
        codegen.compile_source(AFFINE_C, "gnc_fail", compiler=cc, symbols=["affine"])
    msg = str(err.value)
    key = _key(AFFINE_C, cc, [*codegen.DEFAULT_FLAGS, "-fPIC", "-shared"])
    log = cache / f"gnc_fail_{key[:24]}.log"
    assert f"full log in '{log}'" in msg and "(exit 3)" in msg and "fakecc.sh failed" in msg
    first = msg.split("(exit 3): ")[1].split("; full log")[0]
    assert first == ("x.c:1: Error:  " + "0" * 300)[:200]                  # cut at 200 characters
    text = log.read_text()
    assert text.startswith(cc[0] + " ") and "note: first" in text and "-o" in text
    assert sorted(p.name for p in cache.iterdir()) == [log.name]          # no library, no temp


def test_a_failing_compiler_without_an_error_word_gives_its_first_line(tmp_path, cache):
    cc = _fake_cc(tmp_path, 'echo "" >&2\necho "  only this  " >&2\necho "then that" >&2\nexit 1\n')
    with pytest.raises(codegen.CompileError, match=r"\(exit 1\): only this; full log"):
        codegen.compile_source(AFFINE_C, "gnc_fail2", compiler=cc)


def test_a_compiler_that_writes_nothing_is_unusable_and_build_library_falls_back(
        tmp_path, cache, monkeypatch):
    cc = _fake_cc(tmp_path, "exit 0\n")
    with pytest.raises(codegen.UnusableLibraryError, match=r"fakecc.sh\) gave no usable library "
                                                          r"\(no output file\)"):
        codegen.compile_source(AFFINE_C, "gnc_nothing", compiler=cc)
    monkeypatch.setenv("CC", cc[0])
    monkeypatch.setattr(codegen, "_fallback_warned", False)
    x = ca.SX.sym("x")
    f = ca.Function("nothing_f", [x], [2 * x + 1])
    before = codegen.stats().fallbacks
    with pytest.warns(codegen.CodegenFallbackWarning, match="no output file"):
        assert codegen.build_library([f]) is None
    assert codegen.stats().fallbacks == before + 1
    assert codegen.last_compile_was_cache_hit() is None and codegen.stats().last_library is None
    assert not list(cache.glob("*.so")) and not list(cache.glob(".*"))


def test_build_library_names_the_missing_cc(monkeypatch, cache):
    monkeypatch.setattr(codegen, "_fallback_warned", False)
    x = ca.SX.sym("x")
    f = ca.Function("nocc_f", [x], [x])
    monkeypatch.setenv("CC", "/no/such/cc-xyz")
    with pytest.warns(codegen.CodegenFallbackWarning, match=r"C compiler CC='/no/such/cc-xyz' "
                                                           r"not found"):
        assert codegen.build_library(f) is None
    monkeypatch.setattr(codegen, "_fallback_warned", False)
    monkeypatch.setenv("CC", "   ")
    monkeypatch.setattr(codegen.shutil, "which", lambda name: None)
    with pytest.warns(codegen.CodegenFallbackWarning, match=r"no C compiler found \(tried \$CC"):
        assert codegen.build_library(f) is None


def test_find_compiler_order_and_blank_cc(monkeypatch):
    found = {"cc": None, "gcc": "/opt/bin/gcc", "mycc": "/opt/bin/mycc"}
    monkeypatch.setattr(codegen.shutil, "which", lambda name: found.get(name))
    monkeypatch.delenv("CC", raising=False)
    assert codegen.find_compiler() == ["/opt/bin/gcc"]
    found["cc"] = "/usr/bin/cc"
    assert codegen.find_compiler() == ["/usr/bin/cc"]
    monkeypatch.setenv("CC", " ")                    # blank: as if unset
    assert codegen.find_compiler() == ["/usr/bin/cc"]
    monkeypatch.setenv("CC", "mycc -O1 -g")
    assert codegen.find_compiler() == ["/opt/bin/mycc", "-O1", "-g"]


# ---------------------------------------------------------------------------- build_library

@needs_cc
def test_build_library_appends_extra_source_and_its_symbols(cache):
    x = ca.SX.sym("x")
    f = ca.Function("half_f", [x], [x / 2])
    extra = "double extra_three(void) { return 3.0; }"
    lib = codegen.build_library([f], name="gnc_extra", extra_source=extra, symbols=["extra_three"])
    assert lib.name.startswith("gnc_extra_")
    h = ctypes.CDLL(str(lib))
    h.extra_three.restype = ctypes.c_double
    assert h.extra_three() == 3.0
    assert float(ca.external("half_f", str(lib))(5.0)) == 2.5
    meta = json.loads(lib.with_name(lib.name + ".sha256").read_text())
    assert meta["symbols"] == ["half_f", "extra_three"]
    # the default name: gnc_ + the first Function's name; the index file names it too
    lib2 = codegen.build_library(f)
    assert lib2.name.startswith("gnc_half_f_") and lib2 != lib
    (idx,) = (cache / "index").glob("gnc_half_f_*.json")
    entry = json.loads(idx.read_text())
    assert entry["key"] == json.loads(lib2.with_name(lib2.name + ".sha256").read_text())["key"]
    assert idx.name == f"gnc_half_f_{entry['prekey'][:24]}.json"
    assert re.fullmatch(r"[0-9a-f]{64}", entry["prekey"])
    # an index entry whose pre-key field differs from its file's is not trusted
    calls = []
    real = codegen._generate
    import unittest.mock as um
    with um.patch.object(codegen, "_generate", lambda *a, **k: calls.append(1) or real(*a, **k)):
        assert codegen.build_library(f) == lib2 and calls == []
        idx.write_text(json.dumps({**entry, "prekey": "0" * 64}))
        assert codegen.build_library(f) == lib2 and calls == [1]
        idx.write_text(json.dumps({**entry, "key": entry["key"].upper()}))   # not lower hex
        assert codegen.build_library(f) == lib2 and calls == [1, 1]


@needs_cc
def test_the_prekey_separates_what_changes_the_c(cache):
    x = ca.SX.sym("x")
    f = ca.Function("pk_f", [x], [x + 1])
    cc = codegen.find_compiler()
    base = dict(funcs=[f], name="gnc_pk", flags=None, openmp=False, extra_source="",
                options=None, compiler=cc, symbols=["pk_f"])
    k0 = codegen._prekey(**base)
    assert k0 == codegen._prekey(**base)
    others = [dict(name="gnc_pk2"), dict(flags=["-O2"]), dict(openmp=True),
              dict(extra_source="int z;"), dict(options={"casadi_int": "long"}),
              dict(compiler=[*cc, "-g"]), dict(symbols=["pk_f", "more"]),
              dict(funcs=[ca.Function("pk_f", [x], [x + 2])])]
    keys = {codegen._prekey(**{**base, **o}) for o in others}
    assert len(keys) == len(others) and k0 not in keys


@needs_cc
def test_the_prekey_separates_machines_with_and_without_the_direct_libm_symbols(monkeypatch):
    """direct_libm's rewrite depends on the C library: a machine without glibc's __<f>_finite
    symbols generates other C, so it must not find the other machine's library by pre-key."""
    x = ca.SX.sym("x")
    args = dict(funcs=[ca.Function("pk_e", [x], [ca.exp(x)])], name="gnc_pk", flags=None,
                openmp=False, extra_source="", options=None,
                compiler=codegen.find_compiler(), symbols=["pk_e"])
    keys = set()
    for found in (True, False):
        monkeypatch.setattr(codegen, "_DIRECT_LIBM_FOUND", dict.fromkeys(codegen.DIRECT_LIBM,
                                                                          found))
        keys.add(codegen._prekey(**args))
    assert len(keys) == 2


# ------------------------------------------------------------------------------ small helpers

def test_as_list_refusals_and_a_dict():
    x = ca.SX.sym("x")
    f, g = ca.Function("a_f", [x], [x]), ca.Function("b_f", [x], [x])
    assert codegen._as_list({"one": f, "two": g}) == [f, g]
    assert codegen._as_list(f) == [f]
    with pytest.raises(TypeError):
        codegen._as_list([])
    with pytest.raises(TypeError):
        codegen._as_list([f, "b_f"])
    with pytest.raises(ValueError, match="distinct"):
        codegen._as_list([f, ca.Function("a_f", [x], [2 * x])])


def test_library_path_steps_around_folders(tmp_path):
    assert codegen._library_path(tmp_path, "n", "k") == tmp_path / "n_k.so"
    (tmp_path / "n_k.so").mkdir()
    (tmp_path / "n_k~1.so.sha256").mkdir()
    assert codegen._library_path(tmp_path, "n", "k") == tmp_path / "n_k~2.so"


def test_note_reuse_and_the_stats():
    lib = codegen.stats().last_library
    codegen.stats().last_library = Path("/somewhere/gnc_x.so")
    codegen.note_reuse("c")                               # the library stays the last one
    assert codegen.last_compile_was_cache_hit() is True
    assert codegen.stats().last_library == Path("/somewhere/gnc_x.so")
    codegen.note_reuse("vm")
    assert codegen.last_compile_was_cache_hit() is None and codegen.stats().last_library is None
    codegen.stats().last_library = lib


def test_sweep_keeps_young_and_own_temporaries(tmp_path):
    import time

    own = tmp_path / f".gnc_x_1.{os.getpid()}.so.tmp"
    own.write_bytes(b"")
    young_unknown = tmp_path / ".gnc_y.so.tmp"              # no pid in the name, young: kept
    young_unknown.write_bytes(b"")
    old_unknown = tmp_path / ".gnc_z.so.tmp"
    old_unknown.write_bytes(b"")
    os.utime(old_unknown, (time.time() - 100.0,) * 2)
    assert codegen.sweep_stale_temporaries(tmp_path, max_age=50.0) == [old_unknown]
    assert own.exists() and young_unknown.exists()
    os.utime(own, (time.time() - 100.0,) * 2)
    assert codegen.sweep_stale_temporaries(tmp_path, max_age=50.0) == [own]


def test_publish_lock_excludes_another_process(tmp_path):
    probe = ("import fcntl, os, sys\nfd = os.open(sys.argv[1], os.O_RDONLY)\n"
             "try:\n    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)\n    print('free')\n"
             "except BlockingIOError:\n    print('held')\n")
    run = lambda: subprocess.run([sys.executable, "-c", probe, str(tmp_path)],  # noqa: E731
                                 capture_output=True, text=True, check=True).stdout.strip()
    with codegen.publish_lock(tmp_path):
        assert run() == "held"
    assert run() == "free"
    assert list(tmp_path.iterdir()) == []


def test_pair_sin_cos_names_the_temporary_by_the_first_line_and_keeps_other_text():
    src = "\n".join(["int f(void) {", "  a1=sin(a0);", "  a2=a1;", "  a3=cos(a0);",
                     "  a4=cos(a9);", "  a5=sin(a9);", "}", ""])
    out = codegen.pair_sin_cos(src).split("\n")
    assert out == ["int f(void) {", "  a1=sin(a0);", "  casadi_real a0_cos1=cos(a0);", "  a2=a1;",
                   "  a3=a0_cos1;", "  a4=cos(a9);", "  casadi_real a9_sin4=sin(a9);",
                   "  a5=a9_sin4;", "}", ""]
    # a pair already used is not paired again; the same function twice is no pair
    src2 = "\n".join(["int f(void) {", "  a1=sin(a0);", "  a2=sin(a0);", "}"])
    assert codegen.pair_sin_cos(src2) == src2


@needs_cc
def test_pair_sin_cos_in_a_compiled_function_keeps_the_values(cache):
    x = ca.SX.sym("x", 2)
    f = ca.Function("trig_f", [x], [ca.vertcat(ca.sin(x[0]) * x[1], x[1] ** 2,
                                              ca.cos(x[0]) + x[1])])
    g = codegen.compile_function(f)
    import math

    for v in ([0.3, -1.2], [2.0, 0.5]):
        out = [float(e) for e in ca.vertsplit(g(v))]
        assert out == pytest.approx([math.sin(v[0]) * v[1], v[1] ** 2, math.cos(v[0]) + v[1]],
                                    rel=1e-15)



def test_cache_dir_creates_its_parents_and_names_a_folder_it_cannot_create(tmp_path, monkeypatch):
    deep = tmp_path / "a" / "b" / "c"
    monkeypatch.setenv("GNC_SYM_CACHE", str(deep))
    assert codegen.cache_dir() == deep and deep.is_dir()
    assert codegen.cache_dir() == deep                     # again: it exists, fine
    (tmp_path / "file").write_text("x")
    monkeypatch.setenv("GNC_SYM_CACHE", str(tmp_path / "file" / "sub"))
    with pytest.raises(OSError, match="compiled-code cache folder; set GNC_SYM_CACHE") as err:
        codegen.cache_dir()
    assert err.value.filename == str(tmp_path / "file" / "sub")
    monkeypatch.setenv("GNC_SYM_CACHE", "")               # empty: as if unset
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x" / "y"))
    assert codegen.cache_dir() == tmp_path / "x" / "y" / "gnc_sym"


# -------------------------------------------------------------------------- standalone export

@needs_cc
def test_example_program_prints_a_sparse_output_densely_and_zeros_for_an_uncovered_input(
        tmp_path):
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p")
    m = ca.SX(3, 2)                                    # structural zeros except three entries
    m[1, 0] = x[1] + p
    m[0, 1] = 5 * x[0]
    m[2, 1] = x[0] - x[1]
    f = ca.Function("sparse_f", [x, p], [m, x[0] * x[1] + p], ["x", "p"], ["m", "s"])
    names = ['x"0', "x%1\\"]                            # quoted into C strings
    src = codegen.example_main_source(f, "sp", names)
    out = codegen.export_standalone(f, tmp_path / "sp", "sp", src)
    cc = codegen.find_compiler()
    build = subprocess.run([*cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-o", "ex",
                            "example.c", "sp.c", "-lm"], cwd=out, capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(out / "ex"), "0.5", "-3"], capture_output=True, text=True,
                         check=True)
    # p not given: CasADi reads the null pointer as 0; m dense column-major by hand
    assert [float(s) for s in run.stdout.split()] == [0.0, -3.0, 0.0, 2.5, 0.0, 3.5, -1.5]
    bad = subprocess.run([str(out / "ex"), "1"], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.endswith('usage: ' + str(out / "ex")
                                                       + ' x"0 x%1\\\n')
    nan = subprocess.run([str(out / "ex"), "1", "2x"], capture_output=True, text=True)
    assert nan.returncode == 2 and nan.stderr == "not a number: 2x\n"


def test_example_main_source_refuses_a_sparse_input_and_a_bad_name():
    x = ca.SX.sym("x", ca.Sparsity.diag(2))
    f = ca.Function("sp_in", [x], [ca.sum1(ca.densify(x))])
    with pytest.raises(ValueError, match="input 'i0' of sp_in is not dense"):
        codegen.example_main_source(f, "s", ["a", "b"])
    y = ca.SX.sym("y")
    g = ca.Function("g1", [y], [y])
    with pytest.raises(ValueError, match="not a valid C identifier"):
        codegen.example_main_source(g, "1bad", ["y"])
    with pytest.raises(ValueError, match=r"2 argv values .*\[1\]"):
        codegen.example_main_source(g, "ok", ["y", "z"])


def test_library_options_without_the_fast_options(monkeypatch):
    real = ca.CodeGenerator

    def old_casadi(name, opts=None):
        if opts and "static_aux" in opts:
            raise RuntimeError("unknown option static_aux")
        return real(name, opts or {})

    monkeypatch.setattr(codegen, "_LIBRARY_OPTIONS", None)
    monkeypatch.setattr(codegen.ca, "CodeGenerator", old_casadi)
    assert codegen.library_options() == {"with_header": True, "casadi_real": "double"}
    monkeypatch.setattr(codegen, "_LIBRARY_OPTIONS", None)
    monkeypatch.setattr(codegen.ca, "CodeGenerator", real)
    opts = codegen.library_options()
    assert opts == {"with_header": True, "casadi_real": "double", "static_aux": True,
                    "inline_aux": True}
    opts["with_header"] = False                           # a copy: the cached value unchanged
    assert codegen.library_options()["with_header"] is True


@needs_cc
def test_a_cache_that_refuses_the_write_is_an_oserror_naming_the_library(cache, monkeypatch):
    import errno

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(codegen, "_write_sidecar", full)
    with pytest.raises(OSError, match=r"No space left on device \(compiled-code cache; "
                                      r"GNC_SYM_CACHE chooses another folder\)") as err:
        codegen.compile_source(AFFINE_C, "gnc_full", symbols=["affine"])
    key = _key(AFFINE_C, codegen.find_compiler(), [*codegen.DEFAULT_FLAGS, "-fPIC", "-shared"])
    assert err.value.errno == errno.ENOSPC
    assert err.value.filename == str(cache / f"gnc_full_{key[:24]}.so")
    assert list(cache.iterdir()) == []                    # the temporary removed


@needs_cc
def test_a_digest_left_without_its_library_is_rebuilt_with_the_warning(cache):
    lib = codegen.compile_source(AFFINE_C, "gnc_orphan", symbols=["affine"])
    lib.unlink()                                           # the digest stays behind
    with pytest.warns(codegen.CacheRebuildWarning, match="library missing"):
        again = codegen.compile_source(AFFINE_C, "gnc_orphan", symbols=["affine"])
    assert again == lib and _affine(lib)(1.0) == 3.0


def test_a_compiler_that_reports_on_stdout_only(tmp_path, cache):
    cc = _fake_cc(tmp_path, 'echo "x.c:2: error: on stdout"\nexit 4\n')
    with pytest.raises(codegen.CompileError, match=r"\(exit 4\): x.c:2: error: on stdout; full"):
        codegen.compile_source(AFFINE_C, "gnc_stdout", compiler=cc)
    (log,) = cache.glob("gnc_stdout_*.log")
    assert log.read_text().endswith("\n\nx.c:2: error: on stdout\n")


def test_the_fallback_warning_points_at_the_callers_line(monkeypatch, cache):
    monkeypatch.setattr(codegen, "_fallback_warned", False)
    monkeypatch.setenv("CC", "/no/such/cc-abc")
    x = ca.SX.sym("x")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert codegen.build_library(ca.Function("warn_f", [x], [x])) is None
    (w,) = caught
    assert w.filename == __file__                          # stacklevel: the line calling it


def test_pid_alive_of_a_process_of_another_user(monkeypatch):
    def denied(pid, sig):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(codegen.os, "kill", denied)
    assert codegen._pid_alive(12345) is True


def test_sweep_survives_a_temporary_that_vanishes_or_will_not_go(tmp_path, monkeypatch):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stuck = tmp_path / f".gnc_s.{dead.pid}.so.tmp"
    stuck.write_bytes(b"")
    gone = tmp_path / f".gnc_g.{dead.pid}.so.tmp"
    real_glob = Path.glob
    monkeypatch.setattr(Path, "glob", lambda self, pat: iter([gone, *real_glob(self, pat)]))
    real_unlink = Path.unlink

    def unlink(self, *a, **k):
        if self == stuck:
            raise PermissionError(13, "busy")
        return real_unlink(self, *a, **k)

    monkeypatch.setattr(Path, "unlink", unlink)
    assert codegen.sweep_stale_temporaries(tmp_path) == []
    assert stuck.exists()


@needs_cc
def test_default_name_is_the_first_functions_and_an_index_that_cannot_be_written(cache):
    x = ca.SX.sym("x")
    f, g = ca.Function("first_f", [x], [x + 1]), ca.Function("second_f", [x], [x - 1])
    cache.mkdir(parents=True)
    (cache / "index").write_text("a file where the index folder goes")
    lib = codegen.build_library([f, g])
    assert lib.name.startswith("gnc_first_f_")
    assert float(ca.external("second_f", str(lib))(4.0)) == 3.0
    assert (cache / "index").read_text() == "a file where the index folder goes"
    assert codegen.build_library([f, g]) == lib                # the long way, the same library


@needs_cc
def test_an_openmp_library_found_by_its_prekey_still_keeps_libgomp_loaded(cache, monkeypatch):
    """Real bug: the pre-key shortcut returned an -fopenmp library without loading libgomp
    globally (only compile_source did), so a warm process ran OpenMP code against a libgomp
    that could be unloaded first (casadi issue #2447)."""
    x = ca.SX.sym("x")
    f = ca.Function("omp_idx", [x], [3 * x])
    lib = codegen.build_library([f], openmp=True)
    loads = []
    monkeypatch.setattr(codegen, "_load_libgomp", lambda: loads.append(1))
    calls = []
    real = codegen._generate
    monkeypatch.setattr(codegen, "_generate", lambda *a, **k: calls.append(1) or real(*a, **k))
    assert codegen.build_library([f], openmp=True) == lib and calls == []   # the shortcut
    assert loads == [1]
    assert codegen.build_library([f], openmp=False) != lib and loads == [1]


@needs_cc
def test_an_example_with_no_argv_values_and_an_all_zero_output_is_iso_c99(tmp_path):
    """Real bug: with no argv values, ``in`` was only written and ``-Wall -Werror`` refused the
    example ("set but not used"). Built with -pedantic-errors too: no zero-size arrays (the
    buffers of an empty argv and of an output with no nonzeros keep one element)."""
    x = ca.SX.sym("x")
    f = ca.Function("noargs", [x], [2 * x + 1, ca.SX(2, 1)], ["x"], ["y", "z"])
    out = codegen.export_standalone(f, tmp_path / "na", "na",
                                    codegen.example_main_source(f, "na", []))
    cc = codegen.find_compiler()
    build = subprocess.run([*cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic-errors",
                            "-o", "ex", "example.c", "na.c", "-lm"], cwd=out,
                           capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(out / "ex")], capture_output=True, text=True, check=True)
    assert [float(v) for v in run.stdout.split()] == [1.0, 0.0, 0.0]   # x read as 0: 2*0 + 1


@needs_cc
def test_a_folder_and_a_link_under_the_temporary_names_are_stepped_around(tmp_path, monkeypatch):
    monkeypatch.setenv("GNC_SYM_CACHE", str(tmp_path / "a"))
    first = codegen.compile_source(AFFINE_C, "gnc_tmpname", symbols=["affine"])
    b = tmp_path / "b"
    b.mkdir()
    folder = b / f".{first.stem}.{os.getpid()}.so.tmp"       # the first temporary name: a folder
    folder.mkdir()
    target = tmp_path / "keep.txt"
    target.write_text("the user's file")
    link = b / f".{first.stem}.{os.getpid()}_1.so.tmp"       # the second: a link to a user's file
    link.symlink_to(target)
    monkeypatch.setenv("GNC_SYM_CACHE", str(b))
    lib = codegen.compile_source(AFFINE_C, "gnc_tmpname", symbols=["affine"])
    assert lib == b / first.name and _affine(lib)(2.0) == 5.0
    assert folder.is_dir() and link.is_symlink() and target.read_text() == "the user's file"
    assert sorted(p.name for p in b.iterdir()) == sorted([folder.name, link.name, lib.name,
                                                          lib.name + ".sha256"])


def _needs_libgomp(lib) -> bool:
    """Whether the ELF's dynamic section lists libgomp (binutils' readelf, not our code)."""
    out = subprocess.run(["readelf", "-d", str(lib)], capture_output=True, text=True, check=True)
    return "libgomp" in out.stdout


@needs_cc
@pytest.mark.skipif(shutil.which("readelf") is None, reason="no readelf")
def test_compile_function_and_functions_build_without_openmp_unless_asked(cache):
    """A map(4, "openmp") holds an ``omp parallel for``: linked against libgomp only when
    ``openmp=True`` (without -fopenmp the pragma is ignored); the default is without."""
    x = ca.SX.sym("x")
    m = ca.Function("omp_body", [x], [x + 6]).map(4, "openmp")
    g = codegen.compile_function(m)
    assert not _needs_libgomp(codegen.stats().last_library)
    codegen.compile_functions([m])
    assert not _needs_libgomp(codegen.stats().last_library)
    g = codegen.compile_function(m, openmp=True)
    assert _needs_libgomp(codegen.stats().last_library)
    assert [float(v) for v in ca.horzsplit(g(ca.DM([[1, 2, 3, 4]])))] == [7, 8, 9, 10]


def test_a_compiler_killed_by_a_signal_is_a_failed_compile_not_an_empty_one(tmp_path, cache):
    cc = _fake_cc(tmp_path, 'echo "cc1: killed" >&2\nkill -9 $$\n')
    with pytest.raises(codegen.CompileError) as err:
        codegen.compile_source(AFFINE_C, "gnc_killed", compiler=cc)
    assert not isinstance(err.value, codegen.UnusableLibraryError)
    assert "failed (exit -9): cc1: killed; full log in" in str(err.value)


# -- direct_libm and direct_libm_available (round 22) -------------------------------------------

LIBM_C = """/* direct_libm test */
#include <stdio.h>
#include <math.h>
double t_exp(double x) { return exp(x); }
double t_log(double x) { return log(x); }
double t_pow(double x, double y) { return pow(x, y); }
double t_atan2(double y, double x) { return atan2(y, x); }
"""


def test_direct_libm_puts_its_block_right_after_math_h_and_nowhere_without_it():
    head, tail = LIBM_C.split("#include <math.h>")
    out = codegen.direct_libm(LIBM_C)
    if not codegen.direct_libm_available():
        assert out == LIBM_C
        return
    before, after = out.split("#include <math.h>")
    assert before == head and after.endswith(tail) and after.startswith("\n\n/* gnc_sym")
    # each function declared with its own arity and mapped by a macro of that arity
    for n, params in (("exp", "double"), ("log", "double"), ("pow", "double, double"),
                      ("atan2", "double, double")):
        assert f"extern double gnc_{n}_finite({params}) __attribute__" in out
        assert f".symver gnc_{n}_finite,__{n}_finite@GLIBC_2.15" in out
        args = "x" if params == "double" else "x, y"
        assert f"#define {n}({args}) gnc_{n}_finite({args})" in out
    # no <math.h>: nothing to route, the source is returned as it was (and names= is honoured)
    plain = "double f(double x) { return x; }\n"
    assert codegen.direct_libm(plain) == plain
    only_exp = codegen.direct_libm(LIBM_C, names=("exp",))
    assert "gnc_exp_finite" in only_exp and "gnc_pow_finite" not in only_exp


@needs_cc
def test_direct_libm_source_compiles_and_gives_libm_values(cache):
    """The rewritten C, compiled with -Wall -Werror, against Python's math (the same libm)."""
    import math as _m

    src = codegen.direct_libm(LIBM_C)
    lib = codegen.compile_source(src, "gnc_direct_libm_t", flags=[*codegen.DEFAULT_FLAGS, "-Wall",
                                                                   "-Werror"],
                                 symbols=["t_exp", "t_log", "t_pow", "t_atan2"])
    so = ctypes.CDLL(str(lib))
    for n, k in (("t_exp", 1), ("t_log", 1), ("t_pow", 2), ("t_atan2", 2)):
        getattr(so, n).restype = ctypes.c_double
        getattr(so, n).argtypes = [ctypes.c_double] * k
    for x in (0.3, 1.7, 25.0):
        assert so.t_exp(x) == _m.exp(x) and so.t_log(x) == _m.log(x)
        assert so.t_pow(x, 1.3) == _m.pow(x, 1.3) and so.t_pow(1.3, x) == _m.pow(1.3, x)
        assert so.t_atan2(x, -0.4) == _m.atan2(x, -0.4) and so.t_atan2(-0.4, x) == _m.atan2(-0.4, x)


def test_direct_libm_available_looks_each_name_up_once_and_says_no_without_glibc(monkeypatch):
    import ctypes as _ct

    monkeypatch.setattr(codegen, "_DIRECT_LIBM_FOUND", {})
    assert codegen.direct_libm_available(("no_such_libm_fn",)) is False
    assert codegen._DIRECT_LIBM_FOUND == {"no_such_libm_fn": False}
    has = codegen.direct_libm_available(("exp",))
    assert set(codegen._DIRECT_LIBM_FOUND) == {"no_such_libm_fn", "exp"}
    assert codegen.direct_libm_available(("exp", "no_such_libm_fn")) is False
    # looked up once: a second call does not open libm again
    calls = []
    real = _ct.CDLL
    monkeypatch.setattr(_ct, "CDLL", lambda *a, **k: calls.append(a) or real(*a, **k))
    assert codegen.direct_libm_available(("exp",)) is has and not calls
    # no libm.so.6 (another C library): every name missing, none raises
    monkeypatch.setattr(codegen, "_DIRECT_LIBM_FOUND", {})

    def no_libm(*a, **k):
        raise OSError("libm.so.6: cannot open shared object file")

    monkeypatch.setattr(_ct, "CDLL", no_libm)
    assert codegen.direct_libm_available() is False
    assert codegen._DIRECT_LIBM_FOUND == dict.fromkeys(codegen.DIRECT_LIBM, False)
    assert codegen.direct_libm(LIBM_C) == LIBM_C


# -- boundaries and messages tried on both sides (written from a reading, before the seed-8 run) --

def test_a_fresh_compile_stats_counts_nothing_and_knows_no_library():
    """The counters start at zero in a process (the docstring: "Counters ... in this process")."""
    import dataclasses

    assert dataclasses.asdict(codegen.CompileStats()) == {
        "compiles": 0, "cache_hits": 0, "fallbacks": 0, "last_cache_hit": None,
        "last_library": None}


def test_an_elf_longer_than_its_magic_is_a_library_and_a_foreign_one_says_why(tmp_path):
    elf = tmp_path / "long.so"
    elf.write_bytes(b"\x7fELF\x02\x01\x01" + b"\0" * 57)   # a 64-byte ELF header's start
    assert codegen._looks_like_library(elf) is None
    (tmp_path / "a:b").mkdir()
    junk = tmp_path / "a:b" / "junk.so"                    # a colon in the path too
    junk.write_bytes(b"\x7fELX" + b"\0" * 200)
    if sys.platform.startswith("linux"):
        # glibc's dlerror() is "<path>: invalid ELF header": the reason is the part after the
        # last colon, whatever colons the path holds
        assert codegen._check_symbols(junk, ["a"]) == "does not load: invalid ELF header"


@needs_cc
def test_check_symbols_lists_every_missing_symbol_in_order(cache):
    lib = codegen.compile_source(AFFINE_C, "gnc_syms", symbols=["affine"])
    assert codegen._check_symbols(lib, ["affine"]) is None
    assert codegen._check_symbols(lib, ["zeta", "affine", "alpha"]) == "lacks symbol(s) zeta, alpha"


def test_library_path_with_only_the_library_name_taken_is_the_first_alternative(tmp_path):
    (tmp_path / "n_k.so").mkdir()
    assert codegen._library_path(tmp_path, "n", "k") == tmp_path / "n_k~1.so"
    (tmp_path / "n_k~1.so").mkdir()
    (tmp_path / "n_k~2.so").mkdir()
    assert codegen._library_path(tmp_path, "n", "k") == tmp_path / "n_k~3.so"


def test_sweep_age_is_strictly_more_than_max_age_and_one_hour_by_default(tmp_path, monkeypatch):
    """A temporary whose owner may live is removed only when older than ``max_age`` (strictly),
    by default ``STALE_TEMP_AGE`` = one hour: 3599.5 s and 3600 s kept, 3600.5 s removed."""
    import time

    t0 = 1_700_000_000.0
    files = {}
    for label, age in (("a", 3599.5), ("b", 3600.0), ("c", 3600.5)):
        p = tmp_path / f".gnc_{label}.so.tmp"                  # no pid in the name: age decides
        p.write_bytes(b"")
        os.utime(p, (t0 - age, t0 - age))
        files[label] = p
    monkeypatch.setattr(time, "time", lambda: t0)
    assert codegen.STALE_TEMP_AGE == 3600.0
    assert codegen.sweep_stale_temporaries(tmp_path) == [files["c"]]
    assert files["a"].exists() and files["b"].exists()
    assert codegen.sweep_stale_temporaries(tmp_path, max_age=3600.0) == []
    assert sorted(codegen.sweep_stale_temporaries(tmp_path, max_age=3599.9)) == [files["b"]]


def test_sweep_keeps_a_young_temporary_of_a_live_process_and_removes_it_once_dead(tmp_path):
    child = subprocess.Popen(["sleep", "60"])
    try:
        assert codegen._pid_alive(child.pid) is True and codegen._pid_alive(os.getpid()) is True
        tmp = tmp_path / f".gnc_live.{child.pid}.so.tmp"
        side = tmp_path / f".gnc_live_k.so.sha256.{child.pid}.tmp"   # a sidecar's temporary
        tmp.write_bytes(b"")
        side.write_bytes(b"")
        assert codegen.sweep_stale_temporaries(tmp_path) == [] and tmp.exists() and side.exists()
    finally:
        child.kill()
        child.wait()
    assert codegen._pid_alive(child.pid) is False
    assert sorted(codegen.sweep_stale_temporaries(tmp_path)) == sorted([tmp, side])


def test_without_libgomp_it_is_looked_for_once_and_reported_absent(monkeypatch):
    tries = []

    def no_gomp(name, mode=0):
        tries.append((name, mode))
        raise OSError(f"{name}: cannot open shared object file")

    monkeypatch.setattr(codegen, "_LIBGOMP", None)
    monkeypatch.setattr(codegen.ctypes, "CDLL", no_gomp)
    assert codegen._load_libgomp() is False
    assert codegen._load_libgomp() is False
    assert tries == [("libgomp.so.1", ctypes.RTLD_GLOBAL)]


def test_a_non_ascii_identifier_is_no_c_name():
    x = ca.SX.sym("x")
    g = ca.Function("g_ascii", [x], [x])
    assert "caf\u00e9".isidentifier()                   # Python would take it; C99 does not
    with pytest.raises(ValueError, match="'caf\u00e9' is not a valid C identifier"):
        codegen.example_main_source(g, "caf\u00e9", ["x"])
    assert "#include \"cafe.h\"" in codegen.example_main_source(g, "cafe", ["x"])


def test_a_compiler_writing_an_empty_or_foreign_file_is_named_by_the_first_check(tmp_path, cache):
    """The output is checked as a file first (empty, not ELF), then loaded: the reason is the first
    check that fails, and nothing is left in the cache."""
    find_out = 'out=""; prev=""\nfor a in "$@"; do [ "$prev" = "-o" ] && out="$a"; prev="$a"; done\n'
    cc = _fake_cc(tmp_path, find_out + ': > "$out"\n')
    with pytest.raises(codegen.UnusableLibraryError, match=r"usable library \(empty file\)$"):
        codegen.compile_source(AFFINE_C, "gnc_emptyout", compiler=cc, symbols=["affine"])
    cc = _fake_cc(tmp_path, find_out + 'printf "#!/bin/sh\\n" > "$out"\n')
    if sys.platform.startswith("linux"):
        with pytest.raises(codegen.UnusableLibraryError,
                           match=r"usable library \(not an ELF shared library\)$"):
            codegen.compile_source(AFFINE_C, "gnc_textout", compiler=cc, symbols=["affine"])
    assert not list(cache.glob("*.so")) and not list(cache.glob(".*"))


@needs_cc
def test_the_rebuild_warning_points_at_the_line_calling_compile_source(cache):
    lib = codegen.compile_source(AFFINE_C, "gnc_warnline", symbols=["affine"])
    lib.with_name(lib.name + ".sha256").write_text("{not json")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        codegen.compile_source(AFFINE_C, "gnc_warnline", symbols=["affine"])
    (w,) = caught
    assert w.category is codegen.CacheRebuildWarning and "(unreadable digest)" in str(w.message)
    assert w.filename == __file__


@needs_cc
@pytest.mark.skipif(shutil.which("readelf") is None, reason="no readelf")
def test_build_library_and_compile_source_build_without_openmp_by_default(cache):
    x = ca.SX.sym("x")
    m = ca.Function("omp_dflt", [x], [x - 6]).map(4, "openmp")
    assert not _needs_libgomp(codegen.build_library(m))
    src = (b"int count(void) {\n  int n = 0, i;\n#pragma omp parallel for reduction(+:n)\n"
           b"  for (i = 0; i < 4; ++i) n += 1;\n  return n;\n}\n")   # no omp_* call
    lib = codegen.compile_source(src, "gnc_omp_dflt", symbols=["count"])
    assert ctypes.CDLL(str(lib)).count() == 4
    key = _key(src, codegen.find_compiler(), [*codegen.DEFAULT_FLAGS, "-fPIC", "-shared"])
    assert lib.name == f"gnc_omp_dflt_{key[:24]}.so" and not _needs_libgomp(lib)


def test_without_a_cache_variable_the_cache_is_under_the_home_folder(tmp_path, monkeypatch):
    """XDG Base Directory Specification: ``$XDG_CACHE_HOME`` unset or empty means
    ``$HOME/.cache``, so the cache is ``~/.cache/gnc_sym``."""
    monkeypatch.delenv("GNC_SYM_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", "")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert codegen.cache_dir() == tmp_path / "home" / ".cache" / "gnc_sym"
    assert (tmp_path / "home" / ".cache" / "gnc_sym").is_dir()


def test_pair_sin_cos_keeps_a_scope_for_any_indentation():
    """Only a line starting in column 0 opens or closes a function: one space of indentation
    is inside it, and the pair is made."""
    src = "\n".join(["int f(void) {", " a1=sin(a0);", " a2=cos(a0);", "}"])
    assert codegen.pair_sin_cos(src).split("\n") == [
        "int f(void) {", " a1=sin(a0);", " casadi_real a0_cos1=cos(a0);", " a2=a0_cos1;", "}"]


@needs_cc
def test_compile_functions_names_the_file_after_the_first_function(cache):
    x = ca.SX.sym("x")
    f, g = ca.Function("cf_first", [x], [x + 2]), ca.Function("cf_second", [x], [3 * x])
    out = codegen.compile_functions([f, g])
    assert codegen.stats().last_library.name.startswith("gnc_cf_first_")
    assert float(out["cf_first"](1.0)) == 3.0 and float(out["cf_second"](2.0)) == 6.0


def test_a_fresh_process_warns_at_its_first_fallback(tmp_path):
    """In a new process (no test has set ``_fallback_warned``) the first fallback warns, once."""
    code = ("import warnings\nimport casadi as ca\nfrom gnc_sym import codegen\n"
            "warnings.simplefilter('always')\nx = ca.SX.sym('x')\n"
            "for n in ('fw_a', 'fw_b'):\n"
            "    assert codegen.build_library(ca.Function(n, [x], [x])) is None\n")
    env = dict(os.environ, CC="/no/such/cc-fresh", GNC_SYM_CACHE=str(tmp_path))
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stderr.count("CodegenFallbackWarning") == 1
    assert "C compiler CC='/no/such/cc-fresh' not found" in done.stderr
