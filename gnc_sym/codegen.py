"""C code generation for CasADi Functions: compile, cache, load, export.

Every gnc_sym computation that must run fast (an RK4 step folded over 10^6 steps, a Monte Carlo
``map``) is a CasADi :class:`casadi.Function`. This module turns such Functions into C with
:class:`casadi.CodeGenerator`, compiles the C with the system compiler into a shared library and
loads it back with :func:`casadi.external`, so that the compiled Function is called exactly like
the original one.

- Compiled libraries are cached in the user cache directory (``$GNC_SYM_CACHE``, else
  ``$XDG_CACHE_HOME/gnc_sym``, else ``~/.cache/gnc_sym``), keyed by the SHA-256 of the generated C
  source, the compiler command and flags, and ``casadi.__version__``; the second identical request
  compiles nothing. A cached library is loaded only after it is checked (:func:`verify_library`:
  the SHA-256 written beside it when its compile finished, then its symbols via ``ctypes``);
  a damaged or foreign one is rebuilt once with one :class:`CacheRebuildWarning`. Compiles write
  ``.<lib>.<pid>.so.tmp`` and rename it into place (library and digest together, under
  :func:`publish_lock`); temporaries of dead processes are swept.
- Without a C compiler the original Functions are returned (the CasADi virtual machine gives the
  same numbers, only slower) and one :class:`CodegenFallbackWarning` is issued per process.
- :func:`export_standalone` writes a self-contained C project (source, header, Makefile and an
  example program) that builds with ``cc -std=c99 -Wall -Wextra -Werror``.

Reference: CasADi user guide, section "Generating C code"
(https://web.casadi.org/docs/#generating-c-code); ``casadi.external`` for loading.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import hashlib
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import casadi as ca

from gnc_sym.errors import GncError

__all__ = [
    "CodegenFallbackWarning",
    "CacheRebuildWarning",
    "verify_library",
    "sweep_stale_temporaries",
    "publish_lock",
    "note_reuse",
    "CompileError",
    "CompileStats",
    "cache_dir",
    "find_compiler",
    "compile_functions",
    "compile_function",
    "compile_source",
    "library_options",
    "pair_sin_cos",
    "direct_libm",
    "direct_libm_available",
    "build_library",
    "UnusableLibraryError",
    "last_compile_was_cache_hit",
    "stats",
    "export_standalone",
    "example_main_source",
]

#: CodeGenerator options of the standalone export (and the base of :func:`library_options`).
CODEGEN_OPTIONS = {"with_header": True, "casadi_real": "double"}

#: Options added for the cached libraries: CasADi's runtime helpers (``casadi_sq``,
#: ``casadi_sign``, ``casadi_fmin``, ...) emitted ``static inline`` instead of as exported
#: functions, so that the compiler inlines them into the step rather than calling them through
#: the PLT (CasADi 3.8 ``CodeGenerator`` options ``static_aux`` and ``inline_aux``; dropped when
#: the installed CasADi does not know them).
FAST_OPTIONS = {"static_aux": True, "inline_aux": True}

#: Flags used when ``flags`` is not given; ``-fPIC -shared`` are always added.
#:
#: - ``-fno-semantic-interposition``: calls inside the library (driver -> step -> CasADi's
#:   internal function) are direct and may be inlined, not routed through the PLT in case another
#:   library interposes the exported symbol (gcc manual, "Optimize Options");
#: - ``-fno-math-errno``: ``sin``/``cos``/``sqrt`` need not set ``errno``, so gcc may fuse the
#:   ``sin`` and ``cos`` of one argument into one ``sincos`` call and use the ``sqrtsd``
#:   instruction; the values are those of the same libm functions, bit for bit;
#: - ``-ffp-contract=off``: no fused multiply-add contraction where the CPU has FMA (aarch64,
#:   ``-march=native``), so the bits do not depend on the CPU (what the sweep's workers need).
#:
#: None of them changes a floating-point result: the tests compare runs built with these flags
#: bitwise against runs built with plain ``-O2`` and CasADi's default options.
DEFAULT_FLAGS = ("-O2", "-fno-semantic-interposition", "-fno-math-errno", "-ffp-contract=off")

_LIBRARY_OPTIONS = None


def library_options() -> dict:
    """CodeGenerator options of the cached libraries: :data:`CODEGEN_OPTIONS` plus
    :data:`FAST_OPTIONS` when the installed CasADi accepts them (checked once per process)."""
    global _LIBRARY_OPTIONS
    if _LIBRARY_OPTIONS is None:
        opts = {**CODEGEN_OPTIONS, **FAST_OPTIONS}
        try:
            ca.CodeGenerator("gnc_probe", opts)
        except RuntimeError:   # an older CasADi: exported helpers, the same numbers
            opts = dict(CODEGEN_OPTIONS)
        _LIBRARY_OPTIONS = opts
    return dict(_LIBRARY_OPTIONS)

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
    """Whether the most recent request for compiled code was served without compiling.

    ``True`` for a verified cache hit or a run reusing code already loaded in this process,
    ``False`` when the compiler ran, ``None`` before any request and after a VM run or fallback.
    """
    return _STATS.last_cache_hit


def cache_dir() -> Path:
    """Directory holding the compiled libraries.

    ``$GNC_SYM_CACHE`` if set, else ``$XDG_CACHE_HOME/gnc_sym``, else ``~/.cache/gnc_sym``
    (XDG Base Directory Specification); with no home folder either (``HOME`` unset, no passwd
    entry), ``<tmp>/gnc_sym-cache-<uid>``. Created on demand; a folder that cannot be created
    is an ``OSError`` naming it.
    """
    override = os.environ.get("GNC_SYM_CACHE")
    if override:
        path = Path(override).expanduser()
    else:
        base = os.environ.get("XDG_CACHE_HOME")
        if not base:
            try:
                base = str(Path.home() / ".cache")
            except (RuntimeError, KeyError):   # HOME unset and no passwd entry
                base = None
        path = (Path(base).expanduser() / "gnc_sym" if base else
                Path(tempfile.gettempdir()) / f"gnc_sym-cache-{os.getuid()}")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OSError(e.errno, f"{e.strerror} (the compiled-code cache folder; set "
                               "GNC_SYM_CACHE to another one)", str(path)) from None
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
              options: dict | None = None, base: dict | None = None) -> tuple[Path, Path]:
    cg = ca.CodeGenerator(name, {**(CODEGEN_OPTIONS if base is None else base), **(options or {})})
    for f in funcs:
        cg.add(f)
    cg.generate(directory.rstrip("/") + "/")
    return Path(directory) / f"{name}.c", Path(directory) / f"{name}.h"


_TRIG_LINE = re.compile(r"^(\s*)(a\d+)=(sin|cos)\((a\d+)\);$")
_ASSIGN_LINE = re.compile(r"^\s*(a\d+)=")


def pair_sin_cos(source: str) -> str:
    """Put the ``sin`` and the ``cos`` of one argument side by side in CasADi's generated C.

    In the straight-line code CasADi writes for an SX Function (``a12=cos(a03);`` ... many lines
    ... ``a07=sin(a03);``) gcc fuses the two calls into one ``sincos`` only when nothing between
    them stands in its way; after a long stretch it often keeps both (2 of the ship step's 4
    pairs). Here, when ``a03`` is not assigned between the two lines, the second function is
    computed right after the first into a new variable (``casadi_real a03_sin78=sin(a03);``) and
    the later line takes that value (``a07=a03_sin78;``): the same function of the same value,
    so the same bits, now adjacent, so gcc emits one ``sincos`` (with ``-fno-math-errno``).
    Work variables are local to each generated function: the search restarts at every line that
    opens or closes a function (column 0).
    """
    lines = source.split("\n")
    pending: dict = {}   # argument -> (line index, function)
    after: dict = {}     # line index -> line to insert after it
    for i, line in enumerate(lines):
        if line[:1] and not line[:1].isspace():   # a function's start or end: new scope
            pending.clear()
            continue
        m = _TRIG_LINE.match(line)
        if m:
            indent, out, fn, arg = m.groups()
            other = "cos" if fn == "sin" else "sin"
            if pending.get(arg, (None, None))[1] == other:
                j = pending.pop(arg)[0]
                tmp = f"{arg}_{fn}{j}"
                after[j] = f"{indent}casadi_real {tmp}={fn}({arg});"
                lines[i] = f"{indent}{out}={tmp};"
            pending.pop(out, None)
            if out != arg:
                pending[arg] = (i, fn)
            continue
        m = _ASSIGN_LINE.match(line)
        if m:
            pending.pop(m.group(1), None)
    if not after:
        return source
    out_lines = []
    for i, line in enumerate(lines):
        out_lines.append(line)
        if i in after:
            out_lines.append(after[i])
    return "\n".join(out_lines)


#: The libm functions :func:`direct_libm` calls without their errno wrapper.
DIRECT_LIBM = ("exp", "log", "pow", "atan2")

_DIRECT_LIBM_BLOCK = """
/* gnc_sym.codegen.direct_libm: on x86-64 glibc, {names} call the implementations behind
   them (__<f>_finite, the symbols glibc exports since 2.15), not the wrappers that only set
   errno: the same values, bit for bit, without a call and a test per use.
   -DGNC_LIBM_WRAPPERS: the ordinary calls (what the tests compare them with). */
#if defined(__GLIBC__) && defined(__x86_64__) && defined(__GNUC__) && !defined(GNC_LIBM_WRAPPERS)
{decls}#endif
"""


_DIRECT_LIBM_FOUND: dict = {}


def direct_libm_available(names=DIRECT_LIBM) -> bool:
    """Whether this process's C library has every ``__<f>_finite@GLIBC_2.15`` of ``names``.

    Looked up with ``dlvsym`` in ``libm.so.6`` (once per name and process). When one is missing
    (another C library, a glibc built without the compatibility symbols, another target),
    :func:`direct_libm` leaves the source alone, so a library never fails to load for want of
    a symbol and fall back to the CasADi VM.
    """
    missing = [n for n in names if n not in _DIRECT_LIBM_FOUND]
    if missing:
        try:
            libm = ctypes.CDLL("libm.so.6")
            dlvsym = ctypes.CDLL(None).dlvsym
            dlvsym.restype = ctypes.c_void_p
            dlvsym.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_char_p]
            for n in missing:
                _DIRECT_LIBM_FOUND[n] = bool(dlvsym(libm._handle, f"__{n}_finite".encode(),
                                                    b"GLIBC_2.15"))
        except (OSError, AttributeError):       # no libm.so.6 or no dlvsym: not glibc
            for n in missing:
                _DIRECT_LIBM_FOUND[n] = False
    return all(_DIRECT_LIBM_FOUND[n] for n in names)


def direct_libm(source: str, names=DIRECT_LIBM) -> str:
    """``source`` (C that includes ``<math.h>``) with ``exp``, ``log``, ``pow`` and ``atan2``
    routed past glibc's errno wrappers on x86-64 Linux.

    glibc's ``exp`` (``w_exp_template.c``) computes ``r = __ieee754_exp(x)`` and then only sets
    ``errno`` when ``r`` overflowed or underflowed; ``atan2`` (``w_atan2_compat.c``), ``log`` and
    ``pow`` do the same around ``__ieee754_atan2``, ``__ieee754_log``, ``__ieee754_pow``. Built
    with ``-fno-math-errno`` (:data:`DEFAULT_FLAGS`), nothing reads that ``errno``, so each call
    goes to the implementation directly: glibc exports it as ``__exp_finite@GLIBC_2.15`` (and
    ``__log_finite``, ``__pow_finite``, ``__atan2_finite``; the same ifunc that picks the FMA,
    AVX2 or SSE2 version for the wrapper). That saves 14-23 instructions per call: 7 % of the
    UAV step's (18 ``exp`` and 4 ``atan2`` per step; numba calls the wrappers). The values are
    the implementation's either way (tests: overflow, underflow, zeros, infinities and NaN,
    against the ordinary calls and the CasADi VM). The functions are declared ``const`` (as
    ``-fno-math-errno`` makes the library's) and mapped by function-like macros after
    ``#include <math.h>``; other C libraries, targets and compilers keep the plain calls.
    ``asin``/``acos`` are left alone: their wrapper returns a NaN of the other sign out of
    their domain.
    """
    key = "#include <math.h>"
    if key not in source or not direct_libm_available(names):
        return source
    decls = []
    for n in names:
        arity = 2 if n in ("pow", "atan2") else 1
        params = ", ".join(["double"] * arity)
        args = ", ".join("xyz"[:arity])
        decls.append(f"extern double gnc_{n}_finite({params}) __attribute__((const, nothrow, "
                     f"leaf));\n__asm__(\".symver gnc_{n}_finite,__{n}_finite@GLIBC_2.15\");\n"
                     f"#define {n}({args}) gnc_{n}_finite({args})\n")
    block = _DIRECT_LIBM_BLOCK.format(names=", ".join(names), decls="".join(decls))
    i = source.index(key) + len(key)
    return source[:i] + "\n" + block + source[i:]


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


class CacheRebuildWarning(UserWarning):
    """A cached library failed its check (damaged, foreign or incomplete) and is rebuilt."""


#: Temporaries in the cache older than this (seconds) are removed even when their owner may live.
STALE_TEMP_AGE = 3600.0

_TMP_SUFFIX = ".so.tmp"


def _sidecar(lib: Path) -> Path:
    return lib.with_name(lib.name + ".sha256")


def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True   # exists, owned by someone else
    return True


def sweep_stale_temporaries(directory, max_age: float = STALE_TEMP_AGE) -> list[Path]:
    """Remove the compile temporaries (``.<name>.<pid>.so.tmp`` and their sidecars) left in
    ``directory`` by a process that died (its pid no longer exists) or older than ``max_age``
    seconds. Returns the removed paths.
    """
    import time

    removed = []
    now = time.time()
    for p in Path(directory).glob(".*.tmp"):
        parts = p.name.split(".")
        pid = next((int(x) for x in reversed(parts) if x.isdigit()), None)
        try:
            old = now - p.stat().st_mtime > max_age
        except FileNotFoundError:
            continue
        if old or (pid is not None and pid != os.getpid() and not _pid_alive(pid)):
            try:
                p.unlink()
                removed.append(p)
            except OSError:
                pass
    return removed


def _check_symbols(path: Path, symbols) -> str | None:
    """None when ``path`` loads with ctypes and exports every symbol, else the reason."""
    try:
        handle = ctypes.CDLL(str(path))
    except OSError as e:
        return f"does not load: {str(e).split(':')[-1].strip() or e}"
    missing = [s for s in symbols if not hasattr(handle, s)]
    if missing:
        return f"lacks symbol(s) {', '.join(missing)}"
    return None


def _looks_like_library(path: Path) -> str | None:
    size = path.stat().st_size
    if size == 0:
        return "empty file"
    if sys.platform.startswith("linux"):
        with open(path, "rb") as fh:
            if fh.read(4) != b"\x7fELF":
                return "not an ELF shared library"
    return None


def verify_library(lib, symbols, key: str | None = None) -> str | None:
    """Check a cached library before it is loaded; ``None`` when it is good, else the reason.

    Good means: the sidecar ``<lib>.sha256`` (JSON written when the compile finished) exists, names
    the same cache ``key`` and ``symbols``, and its SHA-256 equals that of the library's bytes (so
    the file is the one that was built: not truncated, flipped, emptied or replaced), and then,
    only then, the library loads with ``ctypes`` and exports every symbol.
    """
    import json

    lib = Path(lib)
    side = _sidecar(lib)
    if not lib.exists():
        return "library missing"
    try:
        meta = json.loads(side.read_text())
    except FileNotFoundError:
        return "no digest beside it"
    except (OSError, ValueError):
        return "unreadable digest"
    if not isinstance(meta, dict):
        return "unreadable digest"
    if key is not None and meta.get("key") != key:
        return "digest of another build"
    if list(meta.get("symbols", [])) != list(symbols):
        return "built for other functions"
    if meta.get("size") != lib.stat().st_size or meta.get("sha256") != _file_sha256(lib):
        return "SHA-256 does not match"
    return _check_symbols(lib, symbols)


def _write_sidecar(lib: Path, tmp_lib: Path, symbols, key: str) -> None:
    import json

    meta = {"sha256": _file_sha256(tmp_lib), "size": tmp_lib.stat().st_size, "key": key,
            "symbols": list(symbols)}
    side = _sidecar(lib)
    tmp = side.with_name(f".{side.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(meta))
    os.replace(tmp, side)


def _compile_log(cache: Path, name: str, key: str, cmd, text: str) -> Path:
    log = cache / f"{name}_{key[:24]}.log"
    tmp = log.with_name(f".{log.name}.{os.getpid()}.tmp")
    tmp.write_text(shlex.join(cmd) + "\n\n" + text)
    os.replace(tmp, log)
    return log


@contextlib.contextmanager
def publish_lock(directory):
    """Hold an exclusive lock on the cache folder ``directory`` while a library and its digest are
    put in place (``fcntl.flock`` on the folder itself: no lock file is left behind).

    A library and its ``.sha256`` sidecar are two files, each replaced atomically but not together:
    a process checking the cache between the two would see a digest without its library (or the
    digest of another build) and rebuild with a :class:`CacheRebuildWarning`. Publishing holds
    this lock, and a check that fails is repeated under it before anything is rebuilt, so
    concurrent processes (``pytest -n``, Dask workers on one machine) never see half a pair.
    Compiling itself happens outside the lock. Where ``fcntl`` is missing (Windows) it does nothing.
    """
    try:
        import fcntl
    except ImportError:                  # no flock: the old, unlocked behaviour
        yield
        return
    fd = os.open(str(directory), os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)                     # closing the descriptor releases the lock


def _build_verified(compiler, flag_list, c_path, lib: Path, symbols, key: str,
                    name: str) -> str | None:
    """Compile into ``.<lib>.<pid>.so.tmp``, verify it, write the sidecar, rename into place.

    Returns ``None`` on success, else why the compiler's output is unusable (nothing is left under
    the final name). A compiler that fails raises :class:`CompileError` (one line, log on disk).
    """
    tmp_lib = lib.with_name(f".{lib.stem}.{os.getpid()}{_TMP_SUFFIX}")
    k = 0
    while tmp_lib.is_dir() or tmp_lib.is_symlink():   # someone's folder under our name: another
        k += 1
        tmp_lib = lib.with_name(f".{lib.stem}.{os.getpid()}_{k}{_TMP_SUFFIX}")
    cmd = [*compiler, *flag_list, str(c_path), "-o", str(tmp_lib), "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            lines = [ln for ln in (proc.stderr or proc.stdout or "").splitlines() if ln.strip()]
            first = next((ln for ln in lines if "error" in ln.lower()), lines[0] if lines else "")
            log = _compile_log(lib.parent, name, key, cmd, (proc.stdout or "") + (proc.stderr or ""))
            raise CompileError(f"compiling {name}.c with {Path(compiler[0]).name} failed (exit "
                               f"{proc.returncode}): {first.strip()[:200]}; full log in '{log}'")
        if not tmp_lib.exists():
            return "no output file"
        problem = _looks_like_library(tmp_lib) or _check_symbols(tmp_lib, symbols)
        if problem:
            return problem
        with publish_lock(lib.parent):    # the pair changes together for every reader
            _write_sidecar(lib, tmp_lib, symbols, key)
            os.replace(tmp_lib, lib)
        return None
    finally:
        if tmp_lib.is_file():
            tmp_lib.unlink()


def _library_path(cache: Path, name: str, key: str) -> Path:
    """``<name>_<key>.so`` in ``cache``; if that name (or its sidecar) is taken by a folder, the
    first ``<name>_<key>~N.so`` that is not (deterministic, so later runs find it)."""
    lib = cache / f"{name}_{key}.so"
    k = 0
    while lib.is_dir() or _sidecar(lib).is_dir():
        k += 1
        lib = cache / f"{name}_{key}~{k}.so"
    return lib


def note_reuse(backend: str) -> None:
    """Record that a run used code already built in this process (``backend="c"``: counts as a
    cache hit for :func:`last_compile_was_cache_hit`) or ran on the CasADi VM (``"vm"``: None)."""
    _STATS.last_cache_hit = True if backend == "c" else None
    if backend != "c":
        _STATS.last_library = None


def compile_functions(funcs, name: str | None = None, flags=None, openmp: bool = False
                      ) -> dict[str, ca.Function]:
    """Generate C for CasADi Functions, compile it (cached) and load the result.

    The Functions are written into one C file by ``casadi.CodeGenerator(name, {"with_header":
    True})``, compiled as ``$CC <flags> -fPIC -shared [-fopenmp] name.c -o lib.so -lm`` and loaded
    with ``casadi.external(f.name(), lib.so)``. The library is cached under :func:`cache_dir` with
    the key ``sha256(C source, compiler command, flags, casadi.__version__)``; it is compiled to a
    temporary name, checked (non-empty, loads, exports every Function), its SHA-256 written to
    ``<lib>.sha256`` and moved into place with :func:`os.replace`, so concurrent processes are
    safe and a killed compile leaves nothing under the final name. A cached library is loaded only
    when :func:`verify_library` accepts it; otherwise it is rebuilt once (one
    :class:`CacheRebuildWarning`). A compiler that exits 0 but writes no usable library (e.g.
    ``CC=true``) gives the VM fallback with its warning.

    Parameters
    ----------
    funcs : casadi.Function or sequence or dict of casadi.Function
        Functions to compile; their names must be distinct valid C identifiers.
    name : str, optional
        Name of the generated C file and prefix of its internal symbols; defaults to
        ``"gnc_" + <first function name>``.
    flags : sequence of str, optional
        Compiler flags replacing :data:`DEFAULT_FLAGS`; ``-fPIC -shared`` are always added.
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
        The compiler exists but failed on the generated code (one line; the full compiler log is
        written beside the cache entry and named in the message).
    """
    funcs = _as_list(funcs)
    name = name or f"gnc_{funcs[0].name()}"
    lib = build_library(funcs, name=name, flags=flags, openmp=openmp)
    if lib is None:   # no compiler, or no usable output: the VM (warned once)
        return {f.name(): f for f in funcs}
    return {f.name(): ca.external(f.name(), str(lib)) for f in funcs}


class UnusableLibraryError(CompileError):
    """The compiler ran but wrote no usable library (empty, not loadable, symbols missing)."""


def build_library(funcs, name: str | None = None, flags=None, openmp: bool = False,
                  extra_source: str = "", options: dict | None = None,
                  symbols=()) -> Path | None:
    """Generate C for CasADi Functions (plus ``extra_source``), compile it, cache the library.

    The C file is ``casadi.CodeGenerator(name, {"with_header": True, **options})`` of ``funcs``
    (its ``sin``/``cos`` pairs side by side, :func:`pair_sin_cos`, and ``exp``, ``log``, ``pow``,
    ``atan2`` past glibc's errno wrappers, :func:`direct_libm`: the same bits)
    followed by ``extra_source`` (e.g. the driver loop of :func:`gnc_sym.simulate.compile_run`,
    whose entry points are listed in ``symbols``), compiled by :func:`compile_source` (verified
    cache: the same source never compiles twice, a damaged library is rebuilt).

    Returns
    -------
    pathlib.Path or None
        The shared library, or ``None`` (with one :class:`CodegenFallbackWarning` per process)
        when no C compiler is available or it wrote no usable library: the caller uses the VM.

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
        _fallback(funcs, reason)
        return None
    all_symbols = [f.name() for f in funcs] + list(symbols)
    pre = _prekey(funcs, name, flags, openmp, extra_source, options, compiler, all_symbols)
    lib = _indexed_library(name, pre, all_symbols)
    if lib is not None:
        if openmp:       # as compile_source does: the caller loads an -fopenmp library next
            _load_libgomp()
        return lib
    with tempfile.TemporaryDirectory(prefix="gnc_sym_cg_") as tmp:
        c_path, _ = _generate(funcs, name, tmp, options, base=library_options())
        source = direct_libm(pair_sin_cos(c_path.read_text())).encode()
    if extra_source:
        source += b"\n" + extra_source.encode()
    try:
        lib = compile_source(source, name, flags=flags, openmp=openmp, compiler=compiler,
                             symbols=all_symbols)
    except UnusableLibraryError as e:
        _fallback(funcs, str(e))
        return None
    _index_library(name, pre, lib)
    return lib


def _prekey(funcs, name, flags, openmp, extra_source, options, compiler, symbols) -> str:
    """SHA-256 of everything :func:`build_library`'s C text and flags are made from, without
    generating it: the package source (:func:`gnc_sym.resultcache.source_digest`: the generator,
    the driver templates), CasADi's version, each Function's serialization, the options, flags,
    compiler and symbols, and whether :func:`direct_libm` rewrites the C on this machine
    (:func:`direct_libm_available`; a cache folder shared with a machine whose C library lacks
    the symbols must not hand it a library that needs them). Two calls with the same pre-key
    generate the same C."""
    from gnc_sym.resultcache import source_digest

    h = hashlib.sha256()
    for part in (source_digest(), ca.__version__, name, repr(sorted((options or {}).items())),
                 repr(sorted(library_options().items())), repr(None if flags is None
                                                              else list(flags)),
                 repr(bool(openmp)), " ".join(compiler), extra_source, repr(list(symbols)),
                 repr(direct_libm_available()), *(f.serialize() for f in funcs)):
        h.update(part.encode() if isinstance(part, str) else part)
        h.update(b"\0")
    return h.hexdigest()


def _index_path(name: str, pre: str) -> Path:
    return cache_dir() / "index" / f"{name}_{pre[:24]}.json"


def _indexed_library(name: str, pre: str, symbols) -> Path | None:
    """The library an earlier :func:`build_library` call with this pre-key built, if the index
    names it and :func:`verify_library` accepts it (digest, key, symbols); else ``None`` (the C is
    generated and looked up by its own key as before)."""
    import json

    try:
        meta = json.loads(_index_path(name, pre).read_text())
        if meta.get("prekey") != pre:
            return None
        key = str(meta["key"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    if not re.fullmatch(r"[0-9a-f]{64}", key):
        return None
    lib = _library_path(cache_dir(), name, key[:24])
    if verify_library(lib, symbols, key) is not None:
        return None
    return _count_hit(lib)


def _count_hit(lib: Path) -> Path:
    """Count a verified cached library as this process's last cache hit; return it."""
    _STATS.cache_hits += 1
    _STATS.last_cache_hit = True
    _STATS.last_library = lib
    return lib


def _index_library(name: str, pre: str, lib: Path) -> None:
    """Remember which library the pre-key built (its full key read from the library's digest);
    a cache folder that refuses the write costs only the shortcut."""
    import json

    from gnc_sym.io import write_text_atomic

    try:
        key = json.loads(_sidecar(lib).read_text())["key"]
        path = _index_path(name, pre)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, json.dumps({"prekey": pre, "key": key}), force=True)
    except (OSError, ValueError, KeyError, TypeError):
        pass


def compile_source(source, name: str, flags=None, openmp: bool = False, compiler=None,
                   symbols=()) -> Path:
    """Compile C source into a verified shared library in the cache (or find it there).

    The library is ``cache_dir() / f"{name}_{digest}.so"`` with ``digest`` the first 24 hex
    digits of ``sha256(source, compiler command, flags, casadi.__version__)`` (each part followed
    by a NUL byte), compiled as ``$CC <flags> -fPIC -shared [-fopenmp] name.c -o lib.so -lm`` to
    ``.<lib>.<pid>.so.tmp``, checked (non-empty, loads, exports every name in ``symbols``), its
    SHA-256 written to ``<lib>.sha256`` and moved into place with :func:`os.replace`: concurrent
    processes are safe and a killed compile leaves nothing under the final name. A cached library
    is used only when :func:`verify_library` accepts it; otherwise it is rebuilt once (one
    :class:`CacheRebuildWarning`). Stale temporaries are swept (:func:`sweep_stale_temporaries`).
    This serves the text CasADi generates (:func:`build_library`) and C that travelled to another
    machine (:mod:`gnc_sym.sweep`: each Dask worker compiles the same text once into its cache).

    Parameters
    ----------
    source : bytes or str
        The C translation unit.
    name : str
        Base name of the library (a C identifier is safest).
    flags : sequence of str, optional
        Replaces :data:`DEFAULT_FLAGS`; ``-fPIC -shared`` are always added.
    openmp : bool
        Add ``-fopenmp`` and keep libgomp loaded globally (casadi issue #2447).
    compiler : list of str, optional
        Compiler command; :func:`find_compiler` when omitted.
    symbols : sequence of str
        The entry points the library must export.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    CompileError
        No C compiler, or the compiler rejected the source (one line; the log is on disk).
    UnusableLibraryError
        The compiler exited 0 but wrote no usable library (e.g. ``CC=true``).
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
    full_key = key.hexdigest()
    cache = cache_dir()
    sweep_stale_temporaries(cache)
    lib = _library_path(cache, name, full_key[:24])
    symbols = list(symbols)
    if lib.exists() or _sidecar(lib).exists():
        problem = verify_library(lib, symbols, full_key)
        if problem is not None:
            # another process may be between writing the digest and renaming the library into
            # place (or the reverse, for a replaced pair): look again once it has published
            with publish_lock(cache):
                problem = verify_library(lib, symbols, full_key)
        if problem is None:
            return _count_hit(lib)
        # no deletion first: the rebuild replaces both files atomically, and a concurrent
        # process may just have put a good library there
        warnings.warn(f"cached library '{lib}' failed its check ({problem}); rebuilding it",
                      CacheRebuildWarning, stacklevel=2)
    try:
        with tempfile.TemporaryDirectory(prefix="gnc_sym_cc_") as tmp:
            c_path = Path(tmp) / f"{name}.c"
            c_path.write_bytes(source)
            problem = _build_verified(compiler, flag_list, c_path, lib, symbols, full_key, name)
    except OSError as e:     # a full or read-only cache: name the library the user's run needs
        raise OSError(e.errno, f"{e.strerror} (compiled-code cache; GNC_SYM_CACHE chooses "
                               "another folder)", str(lib)) from None
    if problem is not None:
        raise UnusableLibraryError(f"the C compiler ({shlex.join(compiler)}) gave no usable "
                                   f"library ({problem})")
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
        ``out_dir`` is a file, or is not empty and ``force`` is false (decided before any write).
        The files are written into a hidden folder beside ``out_dir`` and moved in when all are
        complete (:func:`gnc_sym.io.replace_tree`).
    """
    # gnc_sym.io (and through it gnc_sym.model) only here: codegen itself sits below the model
    # layer, so codegen -> io -> model -> simulate -> codegen is no import circle
    from gnc_sym.io import prepare_out_dir, replace_tree, staging_dir

    funcs = _as_list(funcs)
    _check_c_name(name)
    out = prepare_out_dir(out_dir, force=force, create=False)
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
    # all or nothing: the project is written into a hidden folder beside out_dir, then moved in
    with staging_dir(out) as stage:
        for fname, text in ((f"{name}.c", source), (f"{name}.h", header),
                            ("Makefile", makefile), ("example.c", example_c)):
            (stage / fname).write_text(text)
        replace_tree(stage, out, last=("Makefile",))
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
    if not offsets:   # no argv values: `in` is only written, which -Wall -Werror refuses
        lines.append("  (void)in;")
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
