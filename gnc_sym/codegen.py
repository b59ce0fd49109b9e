"""C code generation for CasADi Functions: compile, cache, load, export.

Every gnc_sym computation that must run fast (an RK4 step folded over 10^6 steps, a Monte Carlo
``map``) is a CasADi :class:`casadi.Function`. This module turns such Functions into C with
:class:`casadi.CodeGenerator`, compiles the C with the system compiler into a shared library and
loads it back with :func:`casadi.external`, so that the compiled Function is called exactly like
the original one.

- Compiled libraries are cached in the user cache directory (``$GNC_SYM_CACHE``, else
  ``$XDG_CACHE_HOME/gnc_sym``, else ``~/.cache/gnc_sym``), keyed by the SHA-256 of the generated C
  source, the compiler command and flags, and ``casadi.__version__``; the second identical request
  compiles nothing.
- Without a C compiler the original Functions are returned (the CasADi virtual machine gives the
  same numbers, only slower) and one :class:`CodegenFallbackWarning` is issued per process.
- :func:`export_standalone` writes a self-contained C project (source, header, Makefile and an
  example program) that builds with ``cc -std=c99 -Wall -Wextra -Werror``.

Reference: CasADi user guide, section "Generating C code"
(https://web.casadi.org/docs/#generating-c-code); ``casadi.external`` for loading.
"""

from __future__ import annotations

import ctypes
import dataclasses
import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import casadi as ca

from gnc_sym.errors import GncError
from gnc_sym.io import prepare_out_dir

__all__ = [
    "CodegenFallbackWarning",
    "CompileError",
    "CompileStats",
    "cache_dir",
    "find_compiler",
    "compile_functions",
    "compile_function",
    "compile_source",
    "build_library",
    "last_compile_was_cache_hit",
    "stats",
    "export_standalone",
    "example_main_source",
]

#: CodeGenerator options used for both the cached libraries and the standalone export.
CODEGEN_OPTIONS = {"with_header": True, "casadi_real": "double"}

#: Optimisation flags used when ``flags`` is not given; ``-fPIC -shared`` are always added.
DEFAULT_FLAGS = ("-O2",)

#: Flags the standalone Makefile builds with (the contract of ``gnc-sym codegen``).
STANDALONE_CFLAGS = "-std=c99 -Wall -Wextra -Werror -O2"

# CasADi keeps the standard entry-point signature f(arg, res, iw, w, mem) and f_release(mem) even
# where a function uses none of those buffers, and no CodeGenerator option removes the unused
# parameters (checked for CasADi 3.8.2: unroll_args, avoid_stack, codegen_scalars, force_canonical,
# thread_safe). -Wextra then reports -Wunused-parameter. The pragma below, placed at the top of the
# exported source, silences exactly that diagnostic for that one file, so that the documented
# command line `cc -std=c99 -Wall -Wextra -Werror` builds unchanged.
_STANDALONE_PREAMBLE = """\
/* Added by gnc_sym.codegen: CasADi's entry points keep the standard signature
   f(arg, res, iw, w, mem) even where a function does not use every buffer. */
#if defined(__GNUC__)
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif
"""


class CodegenFallbackWarning(UserWarning):
    """No usable C compiler: the CasADi virtual machine is used instead (same results, slower)."""


class CompileError(GncError, RuntimeError):
    """The C compiler exists but rejected the generated code."""


@dataclasses.dataclass
class CompileStats:
    """Counters of :func:`compile_functions` calls in this process.

    Attributes
    ----------
    compiles : int
        Libraries actually built by the C compiler.
    cache_hits : int
        Requests served from the cache without compiling.
    fallbacks : int
        Requests answered with the CasADi VM because no compiler was found.
    last_cache_hit : bool or None
        Whether the most recent request was a cache hit (``None`` before any request or after a
        fallback).
    last_library : pathlib.Path or None
        Shared library used by the most recent request.
    """

    compiles: int = 0
    cache_hits: int = 0
    fallbacks: int = 0
    last_cache_hit: bool | None = None
    last_library: Path | None = None


_STATS = CompileStats()
_fallback_warned = False
# libgomp loaded with RTLD_GLOBAL and referenced for the life of the process: a library built with
# -fopenmp that is dlopen'ed without it crashes at exit or at the first parallel region
# (casadi issue #2447).
_LIBGOMP = None


def stats() -> CompileStats:
    """Return the live :class:`CompileStats` of this process (no copy)."""
    return _STATS


def last_compile_was_cache_hit() -> bool | None:
    """Return whether the most recent :func:`compile_functions` call was served from the cache."""
    return _STATS.last_cache_hit


def cache_dir() -> Path:
    """Directory holding the compiled libraries.

    ``$GNC_SYM_CACHE`` if set, else ``$XDG_CACHE_HOME/gnc_sym``, else ``~/.cache/gnc_sym``
    (XDG Base Directory Specification). Created on demand.
    """
    override = os.environ.get("GNC_SYM_CACHE")
    if override:
        path = Path(override).expanduser()
    else:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        path = Path(base).expanduser() / "gnc_sym"
    path.mkdir(parents=True, exist_ok=True)
    return path


def find_compiler() -> list[str] | None:
    """Return the C compiler command as an argument list, or ``None`` when there is none.

    ``$CC`` when set (split like a shell word list, e.g. ``CC="ccache gcc"``); a ``$CC`` that names
    a missing program means "no compiler" rather than a silent switch to another one. Otherwise
    ``cc``, then ``gcc``, looked up on ``PATH``.
    """
    env = os.environ.get("CC")
    if env is not None and env.strip():
        cmd = shlex.split(env)
        exe = shutil.which(cmd[0])
        return [exe, *cmd[1:]] if exe else None
    for candidate in ("cc", "gcc"):
        exe = shutil.which(candidate)
        if exe:
            return [exe]
    return None


def _as_list(funcs) -> list[ca.Function]:
    if isinstance(funcs, ca.Function):
        return [funcs]
    if isinstance(funcs, dict):
        funcs = list(funcs.values())
    out = list(funcs)
    if not out or not all(isinstance(f, ca.Function) for f in out):
        raise TypeError("expected a casadi.Function or a non-empty sequence of them")
    names = [f.name() for f in out]
    if len(set(names)) != len(names):
        raise ValueError(f"Function names must be distinct, got {names}")
    return out


def _generate(funcs: list[ca.Function], name: str, directory: str,
              options: dict | None = None) -> tuple[Path, Path]:
    cg = ca.CodeGenerator(name, {**CODEGEN_OPTIONS, **(options or {})})
    for f in funcs:
        cg.add(f)
    cg.generate(directory.rstrip("/") + "/")
    return Path(directory) / f"{name}.c", Path(directory) / f"{name}.h"


def _load_libgomp():
    global _LIBGOMP
    if _LIBGOMP is None:
        try:
            _LIBGOMP = ctypes.CDLL("libgomp.so.1", mode=ctypes.RTLD_GLOBAL)
        except OSError:  # not glibc/gcc (e.g. clang with libomp): the link line pulls it in
            _LIBGOMP = False
    return _LIBGOMP


def _fallback(funcs: list[ca.Function], reason: str) -> dict[str, ca.Function]:
    global _fallback_warned
    _STATS.fallbacks += 1
    _STATS.last_cache_hit = None
    _STATS.last_library = None
    if not _fallback_warned:
        _fallback_warned = True
        warnings.warn(
            f"{reason}; running the CasADi virtual machine instead of generated C "
            "(same results, slower). Set CC to a C compiler to enable code generation.",
            CodegenFallbackWarning,
            stacklevel=3,
        )
    return {f.name(): f for f in funcs}


def compile_functions(funcs, name: str | None = None, flags=None, openmp: bool = False
                      ) -> dict[str, ca.Function]:
    """Generate C for CasADi Functions, compile it (cached) and load the result.

    The Functions are written into one C file by ``casadi.CodeGenerator(name, {"with_header":
    True})``, compiled as ``$CC <flags> -fPIC -shared [-fopenmp] name.c -o lib.so -lm`` and loaded
    with ``casadi.external(f.name(), lib.so)``. The library is cached under :func:`cache_dir` with
    the key ``sha256(C source, compiler command, flags, casadi.__version__)``; it is compiled to a
    temporary name and moved into place with :func:`os.replace`, so concurrent processes are safe.

    Parameters
    ----------
    funcs : casadi.Function or sequence or dict of casadi.Function
        Functions to compile; their names must be distinct valid C identifiers.
    name : str, optional
        Name of the generated C file and prefix of its internal symbols; defaults to
        ``"gnc_" + <first function name>``.
    flags : sequence of str, optional
        Compiler flags replacing the default ``("-O2",)``; ``-fPIC -shared`` are always added.
    openmp : bool
        Add ``-fopenmp`` (needed for ``map(M, "openmp")``) and keep libgomp loaded globally.

    Returns
    -------
    dict of str to casadi.Function
        The compiled Functions by name; the original Functions (CasADi VM) when no C compiler is
        available, with one :class:`CodegenFallbackWarning` per process.

    Raises
    ------
    CompileError
        The compiler exists but failed on the generated code.
    """
    funcs = _as_list(funcs)
    name = name or f"gnc_{funcs[0].name()}"
    compiler = find_compiler()
    if compiler is None:
        cc_env = os.environ.get("CC")
        reason = (f"C compiler CC={cc_env!r} not found" if cc_env and cc_env.strip()
                  else "no C compiler found (tried $CC, cc, gcc)")
        return _fallback(funcs, reason)

    lib = build_library(funcs, name=name, flags=flags, openmp=openmp)
    return {f.name(): ca.external(f.name(), str(lib)) for f in funcs}


def build_library(funcs, name: str | None = None, flags=None, openmp: bool = False,
                  extra_source: str = "", options: dict | None = None) -> Path | None:
    """Generate C for CasADi Functions (plus ``extra_source``), compile it, cache the library.

    The C file is ``casadi.CodeGenerator(name, {"with_header": True, **options})`` of ``funcs``
    followed by ``extra_source`` (e.g. the driver loop of :func:`gnc_sym.simulate.compile_run`),
    compiled by :func:`compile_source` (cached: the same source never compiles twice).

    Returns
    -------
    pathlib.Path or None
        The shared library, or ``None`` when no C compiler is available (the caller falls back).

    Raises
    ------
    CompileError
        The compiler exists but failed on the generated code.
    """
    funcs = _as_list(funcs)
    name = name or f"gnc_{funcs[0].name()}"
    compiler = find_compiler()
    if compiler is None:
        return None
    with tempfile.TemporaryDirectory(prefix="gnc_sym_cg_") as tmp:
        c_path, _ = _generate(funcs, name, tmp, options)
        source = c_path.read_bytes()
    if extra_source:
        source += b"\n" + extra_source.encode()
    return compile_source(source, name, flags=flags, openmp=openmp, compiler=compiler)


def compile_source(source, name: str, flags=None, openmp: bool = False, compiler=None) -> Path:
    """Compile C source into a shared library in the cache (or find it there); return its path.

    The library is ``cache_dir() / f"{name}_{digest}.so"`` with ``digest`` the first 24 hex
    digits of ``sha256(source, compiler command, flags, casadi.__version__)`` (each part followed
    by a NUL byte), compiled as ``$CC <flags> -fPIC -shared [-fopenmp] name.c -o lib.so -lm`` to
    a temporary name and moved into place with :func:`os.replace` (concurrent processes are
    safe). This is what :func:`compile_functions` runs on the text CasADi generates; it also
    serves C that travelled to another machine (:mod:`gnc_sym.sweep`: each Dask worker compiles
    the same text once into its own cache).

    Parameters
    ----------
    source : bytes or str
        The C translation unit.
    name : str
        Base name of the library (a C identifier is safest).
    flags : sequence of str, optional
        Replaces the default ``("-O2",)``; ``-fPIC -shared`` are always added.
    openmp : bool
        Add ``-fopenmp`` and keep libgomp loaded globally (casadi issue #2447).
    compiler : list of str, optional
        Compiler command; :func:`find_compiler` when omitted.

    Returns
    -------
    pathlib.Path
        The shared library.

    Raises
    ------
    CompileError
        No C compiler, or the compiler rejected the source.
    """
    if isinstance(source, str):
        source = source.encode()
    compiler = compiler or find_compiler()
    if compiler is None:
        raise CompileError("no C compiler found (tried $CC, cc, gcc)")
    flag_list = list(DEFAULT_FLAGS if flags is None else flags) + ["-fPIC", "-shared"]
    if openmp:
        flag_list.append("-fopenmp")
        _load_libgomp()
    key = hashlib.sha256()
    for part in (source, " ".join(compiler).encode(), " ".join(flag_list).encode(),
                 ca.__version__.encode()):
        key.update(part)
        key.update(b"\0")
    digest = key.hexdigest()[:24]
    cache = cache_dir()
    lib = cache / f"{name}_{digest}.so"
    if lib.exists():
        _STATS.cache_hits += 1
        _STATS.last_cache_hit = True
    else:
        with tempfile.TemporaryDirectory(prefix="gnc_sym_cc_") as tmp:
            c_path = Path(tmp) / f"{name}.c"
            c_path.write_bytes(source)
            fd, tmp_lib = tempfile.mkstemp(prefix=f".{name}_", suffix=".so.tmp", dir=cache)
            os.close(fd)
            cmd = [*compiler, *flag_list, str(c_path), "-o", tmp_lib, "-lm"]
            try:
                proc = subprocess.run(cmd, capture_output=True, text=True)
                if proc.returncode != 0:
                    tail = "\n".join(proc.stderr.strip().splitlines()[-20:])
                    raise CompileError(f"compiling {name}.c failed ({shlex.join(cmd)}):\n{tail}")
                os.replace(tmp_lib, lib)
            finally:
                if os.path.exists(tmp_lib):
                    os.unlink(tmp_lib)
        _STATS.compiles += 1
        _STATS.last_cache_hit = False
    _STATS.last_library = lib
    return lib


def compile_function(f: ca.Function, name: str | None = None, flags=None,
                     openmp: bool = False) -> ca.Function:
    """Compile one CasADi Function to C and load it; see :func:`compile_functions`.

    Returns the compiled Function (same inputs, outputs and numbers as ``f``), or ``f`` itself when
    no C compiler is available.
    """
    return compile_functions([f], name=name, flags=flags, openmp=openmp)[f.name()]


def _check_c_name(name: str) -> None:
    if not (name.isidentifier() and name.isascii()):
        raise ValueError(f"{name!r} is not a valid C identifier")


def export_standalone(funcs, out_dir, name: str, example_c: str, force: bool = False) -> Path:
    """Write a standalone C project for CasADi Functions.

    Files written into ``out_dir``: ``<name>.c`` and ``<name>.h`` (from ``casadi.CodeGenerator``
    with ``{"with_header": True, "casadi_real": "double"}``), ``example.c`` (``example_c``
    verbatim) and a ``Makefile`` whose default target builds ``example`` with
    ``$(CC) -std=c99 -Wall -Wextra -Werror -O2 -o example example.c <name>.c -lm``.

    Parameters
    ----------
    funcs : casadi.Function or sequence of casadi.Function
        Functions to export; each becomes ``int <fname>(arg, res, iw, w, mem)`` in ``<name>.c``.
    out_dir : str or os.PathLike
        Destination folder; created if missing.
    name : str
        Base name of the C source and header (a C identifier).
    example_c : str
        Text of ``example.c``, e.g. from :func:`example_main_source`.
    force : bool
        Allow writing into a non-empty ``out_dir`` (only the four files above are replaced).

    Returns
    -------
    pathlib.Path
        The output folder.

    Raises
    ------
    OutputExistsError
        ``out_dir`` is not empty (or is a file) and ``force`` is false.
    """
    funcs = _as_list(funcs)
    _check_c_name(name)
    out = prepare_out_dir(out_dir, force=force)
    with tempfile.TemporaryDirectory(prefix="gnc_sym_export_") as tmp:
        c_path, h_path = _generate(funcs, name, tmp)
        source = _STANDALONE_PREAMBLE + c_path.read_text()
        header = h_path.read_text()
    makefile = (
        "# Generated by gnc_sym.codegen.export_standalone\n"
        f"CFLAGS = {STANDALONE_CFLAGS}\n"
        "LDLIBS = -lm\n\n"
        f"example: example.c {name}.c {name}.h\n"
        f"\t$(CC) $(CFLAGS) -o example example.c {name}.c $(LDLIBS)\n\n"
        "clean:\n\trm -f example\n\n"
        ".PHONY: clean\n"
    )
    for fname, text in ((f"{name}.c", source), (f"{name}.h", header),
                        ("Makefile", makefile), ("example.c", example_c)):
        (out / fname).write_text(text)
    return out


def _c_string(text: str) -> str:
    return text.replace("\\", "\\\\").replace('"', '\\"').replace("%", "%%")


def example_main_source(func: ca.Function, name: str, argv_inputs: list[str]) -> str:
    """Return the text of an ``example.c`` that evaluates ``func`` on numbers given in argv.

    ``example a1 a2 ... aN`` parses the N doubles with ``strtod`` into the first input(s) of
    ``func`` in order (each input dense, column-major; inputs not covered are passed as null
    pointers, which CasADi reads as zeros), sizes the work buffers with ``<fname>_work``, calls
    ``<fname>(arg, res, iw, w, mem)`` (the CasADi C API) and prints every element of every output,
    dense and column-major, one per line with ``printf("%.17g\\n")`` (round-trip precision).

    Parameters
    ----------
    func : casadi.Function
        Function exported by :func:`export_standalone` (its C name is ``func.name()``).
    name : str
        Base name of the generated header, included as ``"<name>.h"``.
    argv_inputs : list of str
        Names of the command-line arguments, in order (used in the usage message); their number
        must fill whole inputs.

    Returns
    -------
    str
        C99 source that builds warning-free with ``-Wall -Wextra -Werror``.
    """
    _check_c_name(name)
    fname = func.name()
    n_args = len(argv_inputs)
    offsets, covered, total = [], 0, 0
    while total < n_args and covered < func.n_in():
        sp = func.sparsity_in(covered)
        if not sp.is_dense():
            raise ValueError(f"input {func.name_in(covered)!r} of {fname} is not dense")
        offsets.append(total)
        total += sp.numel()
        covered += 1
    if total != n_args:
        raise ValueError(f"{n_args} argv values do not fill whole inputs of {fname} "
                         f"(input sizes {[func.numel_in(i) for i in range(func.n_in())]})")
    usage = _c_string(" ".join(argv_inputs))
    lines = [
        f"/* Example program generated by gnc_sym.codegen for {fname} (header {name}.h).",
        f"   Usage: example {' '.join(argv_inputs)}",
        "   Prints every output element, one per line, with %.17g. */",
        "#include <stdio.h>",
        "#include <stdlib.h>",
        f'#include "{name}.h"',
        "",
        "int main(int argc, char* argv[]) {",
        f"  casadi_real in[{max(n_args, 1)}];",
    ]
    for k in range(func.n_out()):
        lines.append(f"  casadi_real out{k}[{max(func.nnz_out(k), 1)}];")
    lines += [
        "  casadi_int sz_arg, sz_res, sz_iw, sz_w, i;",
        "  const casadi_real** arg;",
        "  casadi_real** res;",
        "  casadi_int* iw;",
        "  casadi_real* w;",
        "  int mem, flag;",
        f"  if (argc != {n_args + 1}) {{",
        f'    fprintf(stderr, "usage: %s {usage}\\n", argv[0]);',
        "    return 2;",
        "  }",
        f"  for (i = 0; i < {n_args}; ++i) {{",
        "    char* end;",
        "    in[i] = strtod(argv[i + 1], &end);",
        "    if (end == argv[i + 1] || *end != '\\0') {",
        '      fprintf(stderr, "not a number: %s\\n", argv[i + 1]);',
        "      return 2;",
        "    }",
        "  }",
        f"  if ({fname}_work(&sz_arg, &sz_res, &sz_iw, &sz_w)) return 1;",
        "  arg = (const casadi_real**)malloc(sizeof(*arg) * (size_t)(sz_arg + 1));",
        "  res = (casadi_real**)malloc(sizeof(*res) * (size_t)(sz_res + 1));",
        "  iw = (casadi_int*)malloc(sizeof(*iw) * (size_t)(sz_iw + 1));",
        "  w = (casadi_real*)malloc(sizeof(*w) * (size_t)(sz_w + 1));",
        "  if (!arg || !res || !iw || !w) return 1;",
        "  for (i = 0; i < sz_arg; ++i) arg[i] = 0;",
        "  for (i = 0; i < sz_res; ++i) res[i] = 0;",
    ]
    for k, off in enumerate(offsets):
        lines.append(f"  arg[{k}] = in + {off};")
    for k in range(func.n_out()):
        lines.append(f"  res[{k}] = out{k};")
    lines += [
        f"  {fname}_incref();",
        f"  mem = {fname}_checkout();",
        f"  flag = {fname}(arg, res, iw, w, mem);",
        f"  {fname}_release(mem);",
        f"  {fname}_decref();",
        "  if (flag) {",
        f'    fprintf(stderr, "{fname} failed (%d)\\n", flag);',
        "    return 1;",
        "  }",
    ]
    for k in range(func.n_out()):
        sp = func.sparsity_out(k)
        if sp.is_dense():
            lines.append(f'  for (i = 0; i < {sp.nnz()}; ++i) printf("%.17g\\n", out{k}[i]);')
        else:  # scatter nonzeros into dense column-major order; structural zeros print 0
            index = [-1] * sp.numel()
            for nz, (r, c) in enumerate(zip(sp.row(), sp.get_col())):
                index[r + c * sp.size1()] = nz
            lines.append(f"  {{ static const int map{k}[{max(len(index), 1)}] = "
                         f"{{{', '.join(map(str, index or [-1]))}}};")
            lines.append(f"    for (i = 0; i < {len(index)}; ++i) printf(\"%.17g\\n\", "
                         f"map{k}[i] < 0 ? 0.0 : out{k}[map{k}[i]]); }}")
    lines += ["  free(arg);", "  free(res);", "  free(iw);", "  free(w);", "  return 0;", "}", ""]
    return "\n".join(lines)
