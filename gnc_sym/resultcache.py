"""Verified across-run cache of computed results (symbolic derivations, deterministic runs).

The compiled-code cache of :mod:`gnc_sym.codegen` keeps shared libraries between runs; this module
keeps, in the same folder (:func:`gnc_sym.codegen.cache_dir`, sub-folder ``results``: it works
without ``HOME``), what the derivations compute from them: SymPy expressions (as ``srepr`` text),
numbers and arrays (their exact bytes). The rules are those of the compiled-code cache:

- **Keyed on everything that produced the entry**: the SHA-256 of every file of the
  installed ``gnc_sym`` package (engine, ``models``, ``derivations``), the versions of Python and
  of the numerical libraries, the entry's kind and its inputs (parameters, arrays by their bytes).
  An edited source file gives a new key: nothing stale is ever looked up.
- **Verified before use**: the entry's text carries the SHA-256 of its payload and its full key;
  the decoded value must then pass the caller's ``check`` -- a numeric spot check of the loaded
  expression against the CasADi model at random points (:func:`gnc_sym.derivation.same_as_casadi`),
  or a re-run of sampled runs compared bit for bit. An entry that fails any of these is
  recomputed (never trusted) and rewritten, with one :class:`gnc_sym.codegen.CacheRebuildWarning`.
- **Stored only when exact**: a value is written only when decoding its encoding gives it back
  (SymPy ``==``, arrays bit for bit, the same types), so a hit returns what the computation
  returned; a value that cannot be encoded is simply not cached.
- **Written whole or not at all**: :func:`gnc_sym.io.write_text_atomic` (temporary name, then
  ``os.replace``); a full or read-only cache folder costs the cache, never the answer. Large
  arrays (:data:`BLOB_BYTES`) go raw into a data file beside the entry, written first; the
  entry's first line holds its SHA-256 too, checked before anything is decoded.

``GNC_SYM_RESULT_CACHE=off`` computes everything afresh and neither reads nor writes the cache
(the compiled-code cache is unaffected). :func:`stats` counts hits, computations and rejections in
this process (``gnc-sym solve --profile`` prints them).
"""
from __future__ import annotations

import base64
import dataclasses
import hashlib
import json
import os
import sys
import warnings
from pathlib import Path

import numpy as np

__all__ = ["ResultCacheStats", "cached", "enabled", "source_digest", "entry_key", "entry_path",
           "encode", "decode", "stats", "reset_stats"]

#: Bumped when the entry format changes (part of every key). 2: large arrays in a data file;
#: 3: SymPy matrices carry their shape.
FORMAT = 3

#: Arrays of at least this many bytes go, raw, into the entry's data file ``<entry>.bin`` (its
#: SHA-256 in the entry's first line): 3f's 12 MB of runs load in 0.02 s instead of 0.13 s of
#: UTF-8, JSON and base64 decoding.
BLOB_BYTES = 1 << 16

_VERSIONED = ("casadi", "numpy", "sympy", "scipy", "cvxpy", "clarabel")


@dataclasses.dataclass
class ResultCacheStats:
    """Counters of :func:`cached` calls in this process.

    Attributes
    ----------
    hits : int
        Entries loaded and verified.
    computed : int
        Entries computed (absent, disabled or rejected).
    rejected : int
        Entries found but refused (bad digest, foreign key, unreadable, failed check).
    not_stored : int
        Computed values that were not written (not encodable exactly, or the folder refused).
    """

    hits: int = 0
    computed: int = 0
    rejected: int = 0
    not_stored: int = 0


_STATS = ResultCacheStats()
_SOURCE_DIGEST: str | None = None
_MEMO: dict = {}
_SYMPY_NS: dict | None = None
_VERSIONS: dict | None = None


def stats() -> ResultCacheStats:
    """The counters of this process (:class:`ResultCacheStats`)."""
    return _STATS


def reset_stats() -> None:
    """Zero the counters and forget the entries loaded in this process (tests)."""
    global _SOURCE_DIGEST
    _STATS.hits = _STATS.computed = _STATS.rejected = _STATS.not_stored = 0
    _SOURCE_DIGEST = None
    _MEMO.clear()


def enabled() -> bool:
    """False when ``GNC_SYM_RESULT_CACHE`` is ``off``, ``0``, ``no`` or ``false``."""
    return os.environ.get("GNC_SYM_RESULT_CACHE", "").strip().lower() not in (
        "off", "0", "no", "false")


def _source_files():
    """Every file of the gnc_sym package and its installed sub-packages (``.py`` and package data
    such as the C templates; no bytecode), with a stable relative name (package, path inside)."""
    import gnc_sym

    roots = [("gnc_sym", p) for p in gnc_sym.__path__]
    for sub in ("models", "derivations"):
        try:
            mod = __import__(f"gnc_sym.{sub}", fromlist=["__path__"])
        except ImportError:   # pragma: no cover - an install without the sub-package
            continue
        roots += [(f"gnc_sym.{sub}", p) for p in mod.__path__]
    out = []
    for pkg, root in roots:
        base = Path(root)
        for f in sorted(base.rglob("*")):   # the .py files and the data they read (templates)
            if "__pycache__" in f.parts or not f.is_file() or f.suffix in (".pyc", ".so"):
                continue
            out.append((f"{pkg}/{f.relative_to(base).as_posix()}", f))
    return sorted(set(out))


def source_digest() -> str:
    """SHA-256 of the package source that produces the cached results.

    Over the sorted (name, bytes) of every file of ``gnc_sym``, ``gnc_sym.models`` and
    ``gnc_sym.derivations`` (:func:`_source_files`; each part followed by a NUL byte); computed
    once per process.
    """
    global _SOURCE_DIGEST
    if _SOURCE_DIGEST is None:
        h = hashlib.sha256()
        for name, path in _source_files():
            h.update(name.encode())
            h.update(b"\0")
            h.update(path.read_bytes())
            h.update(b"\0")
        _SOURCE_DIGEST = h.hexdigest()
    return _SOURCE_DIGEST


def _versions():
    global _VERSIONS
    if _VERSIONS is not None:
        return _VERSIONS
    from importlib import metadata

    out = {"python": sys.version.split()[0]}
    for name in _VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    _VERSIONS = out
    return out


# -- encoding ---------------------------------------------------------------------------------

def encode(value, blobs=None):
    """A JSON-able form of ``value`` that :func:`decode` turns back into an equal value.

    Numbers, strings, ``None`` and booleans as themselves (floats by ``repr``, exact); lists;
    tuples and dicts tagged (dict keys may be any encodable value, e.g. SymPy symbols); numpy
    arrays and scalars by dtype, shape and bytes (base64; with a list ``blobs``, an array of
    :data:`BLOB_BYTES` or more is appended to it raw and encoded by its offset and length in
    their concatenation); SymPy expressions by ``srepr`` and SymPy matrices entry by entry with
    their shape. Anything else raises ``TypeError``.
    """
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, int) and type(value) is int:
        return value
    if type(value) is float:
        return {"f": repr(value)}     # repr is exact (and keeps nan, inf, -0.0)
    if type(value) is complex:
        return {"c": [repr(value.real), repr(value.imag)]}
    if type(value) is list:
        return [encode(v, blobs) for v in value]
    if type(value) is tuple:
        return {"t": [encode(v, blobs) for v in value]}
    if type(value) is dict:
        return {"d": [[encode(k, blobs), encode(v, blobs)] for k, v in value.items()]}
    if isinstance(value, np.ndarray):
        if value.dtype.hasobject:
            raise TypeError("object arrays are not cacheable")
        # C order; the reshape keeps a 0-d array 0-d (np.ascontiguousarray makes it 1-d)
        a = np.ascontiguousarray(value).reshape(value.shape)
        if blobs is not None and a.nbytes >= BLOB_BYTES:
            blobs.append(a.tobytes())
            return {"b": [sum(map(len, blobs[:-1])), a.nbytes], "dtype": a.dtype.str,
                    "shape": list(a.shape)}
        return {"a": base64.b64encode(a.tobytes()).decode("ascii"), "dtype": a.dtype.str,
                "shape": list(a.shape)}
    if isinstance(value, np.generic):
        a = np.asarray(value)
        return {"g": base64.b64encode(a.tobytes()).decode("ascii"), "dtype": a.dtype.str}
    sympy = sys.modules.get("sympy")
    if sympy is not None:
        if isinstance(value, sympy.MatrixBase):
            return {"M": [[sympy.srepr(value[i, j]) for j in range(value.cols)]
                          for i in range(value.rows)], "shape": [value.rows, value.cols],
                    "immutable": isinstance(value, sympy.ImmutableMatrix)}
        if isinstance(value, sympy.Basic):
            return {"s": sympy.srepr(value)}
    raise TypeError(f"{type(value).__name__} is not cacheable")


def decode(obj, blob=b""):
    """The value :func:`encode` encoded, ``blob`` the concatenated ``blobs`` of the encoding
    (SymPy is imported only when an entry holds SymPy)."""
    if obj is None or isinstance(obj, (bool, str, int)):
        return obj
    if isinstance(obj, list):
        return [decode(v, blob) for v in obj]
    if "f" in obj:
        return float(obj["f"])
    if "c" in obj:
        return complex(float(obj["c"][0]), float(obj["c"][1]))
    if "t" in obj:
        return tuple(decode(v, blob) for v in obj["t"])
    if "d" in obj:
        return {decode(k, blob): decode(v, blob) for k, v in obj["d"]}
    if "b" in obj:
        start, size = obj["b"]
        if start < 0 or start + size > len(blob):
            raise ValueError("an array outside the entry's data file")
        dtype = np.dtype(obj["dtype"])
        a = np.frombuffer(blob, dtype=dtype, count=size // dtype.itemsize, offset=start)
        return a.reshape(tuple(obj["shape"])).copy()
    if "a" in obj:
        a = np.frombuffer(base64.b64decode(obj["a"]), dtype=np.dtype(obj["dtype"]))
        return a.reshape(tuple(obj["shape"])).copy()
    if "g" in obj:
        return np.frombuffer(base64.b64decode(obj["g"]), dtype=np.dtype(obj["dtype"]))[0]
    import sympy

    if "M" in obj:
        cls = sympy.ImmutableMatrix if obj["immutable"] else sympy.Matrix
        rows, cols = obj["shape"]          # (a matrix with no rows has no row to count columns)
        return cls(rows, cols, [_parse(e) for row in obj["M"] for e in row])
    if "s" in obj:
        return _parse(obj["s"])
    raise ValueError(f"unknown cache encoding {sorted(obj)}")


def _parse(text):
    """A SymPy object from its ``srepr`` text (evaluated in SymPy's namespace only)."""
    global _SYMPY_NS
    if _SYMPY_NS is None:
        import sympy

        _SYMPY_NS = {k: getattr(sympy, k) for k in dir(sympy) if not k.startswith("_")}
    return eval(text, {"__builtins__": {}}, _SYMPY_NS)   # noqa: S307 - our srepr, digest-checked


def _same(a, b) -> bool:
    """``a`` and ``b`` are the same value: the same types, arrays bit for bit, SymPy ``==``."""
    if type(a) is not type(b):
        return False
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, np.generic):
        return a.dtype == b.dtype and a.tobytes() == b.tobytes()
    if isinstance(a, float):
        return repr(a) == repr(b)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict):
        return (len(a) == len(b) and list(map(repr, a)) == list(map(repr, b))
                and all(_same(x, y) for x, y in zip(a.values(), b.values())))
    sympy = sys.modules.get("sympy")
    if sympy is not None and isinstance(a, sympy.MatrixBase):
        return a.shape == b.shape and all(_same(x, y) for x, y in zip(a, b))
    if sympy is not None and isinstance(a, sympy.Basic):
        return a == b and sympy.srepr(a) == sympy.srepr(b)
    return a == b


# -- entries ----------------------------------------------------------------------------------

def entry_key(kind: str, inputs) -> str:
    """Full SHA-256 key of an entry: its format, kind, inputs (by :func:`encode`), the package
    source (:func:`source_digest`) and the library versions."""
    text = json.dumps({"format": FORMAT, "kind": kind, "inputs": encode(inputs),
                       "source": source_digest(), "versions": _versions()},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def entry_path(kind: str, key: str) -> Path:
    """Where the entry of ``kind`` with full ``key`` lives: ``cache_dir()/results/<kind>_<key[:24]>.json``."""
    from .codegen import cache_dir

    safe = "".join(c if c.isalnum() or c in "._-" else "_" for c in kind)
    return cache_dir() / "results" / f"{safe}_{key[:24]}.json"


def _load(path: Path, key: str):
    """(value, None) for a sound entry, (None, reason) otherwise."""
    try:
        text = path.read_text(encoding="utf-8")
        head, _, payload = text.partition("\n")
        meta = json.loads(head)
    except (OSError, UnicodeDecodeError, ValueError) as e:
        return None, f"unreadable ({type(e).__name__})"
    if not isinstance(meta, dict) or meta.get("key") != key:
        return None, "written for another key"
    if hashlib.sha256(payload.encode()).hexdigest() != meta.get("sha256"):
        return None, "its SHA-256 does not match its content"
    blob = b""
    if "blob_sha256" in meta:
        try:
            blob = path.with_suffix(".bin").read_bytes()
        except OSError as e:
            return None, f"its data file is unreadable ({type(e).__name__})"
        if hashlib.sha256(blob).hexdigest() != meta["blob_sha256"]:
            return None, "its data file's SHA-256 does not match its content"
    try:
        return decode(json.loads(payload), blob), None
    except Exception as e:  # noqa: BLE001 - any damage is a rejection, never a crash
        return None, f"does not decode ({type(e).__name__})"


def _store(path: Path, key: str, value) -> bool:
    from .io import atomic_write, write_text_atomic

    blobs = []
    try:
        enc = encode(value, blobs)
        payload = json.dumps(enc, separators=(",", ":"), allow_nan=False)
        blob = b"".join(blobs)
        if not _same(decode(json.loads(payload), blob), value):
            return False
    except (TypeError, ValueError):
        return False
    meta = {"key": key, "sha256": hashlib.sha256(payload.encode()).hexdigest()}
    if blobs:   # the data file first: an entry names only a data file already whole
        meta["blob_sha256"] = hashlib.sha256(blob).hexdigest()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if blobs:
            with atomic_write(path.with_suffix(".bin"), force=True, mode="wb") as fh:
                fh.write(blob)
        write_text_atomic(path, json.dumps(meta) + "\n" + payload, force=True)
    except OSError:
        return False
    return True


def cached(kind: str, inputs, compute, check=None):
    """``compute()``, or its result from an earlier run when that one is verified.

    Parameters
    ----------
    kind : str
        What is computed (e.g. ``"problem1.pd_symbolic"``); names the entry's file.
    inputs
        Everything besides the package source the result depends on (parameters, arrays, the
        backend): any value :func:`encode` accepts. Part of the key.
    compute : callable
        ``compute() -> value``, the computation itself.
    check : callable, optional
        ``check(value) -> bool``, applied to a loaded value before it is used: a numeric spot
        check against the CasADi model (:func:`gnc_sym.derivation.same_as_casadi`) or a re-run of
        sampled runs. A loaded value that fails it is recomputed; a computed value that fails it
        is returned but not stored.

    Returns
    -------
    object
        The value. Loaded and stored entries are memoised for the rest of the process: treat
        them as read-only. A cache folder that cannot be created or written costs the cache, not
        the value.
    """
    if not enabled():
        _STATS.computed += 1
        return compute()
    key = entry_key(kind, inputs)
    if key in _MEMO:
        return _MEMO[key]
    try:
        path = entry_path(kind, key)
    except OSError:          # no usable cache folder: the answer, without the cache
        _STATS.computed += 1
        _STATS.not_stored += 1
        return compute()
    if path.exists():
        value, problem = _load(path, key)
        if problem is None and check is not None:
            try:
                ok = bool(check(value))
            except Exception as e:  # noqa: BLE001 - a check that cannot run rejects the entry
                ok, problem = False, f"its check raised {type(e).__name__}: {e}"
            if not ok and problem is None:
                problem = "it failed its numeric check"
        if problem is None:
            _STATS.hits += 1
            _MEMO[key] = value
            return value
        _STATS.rejected += 1
        from .codegen import CacheRebuildWarning

        warnings.warn(f"cached result '{path}' is not used ({problem}); recomputing it",
                      CacheRebuildWarning, stacklevel=2)
    value = compute()
    _STATS.computed += 1
    # a value its own check rejects (a tolerance too tight for these inputs) is not stored: it
    # would be rejected, warned about and recomputed on every later run
    if _passes(check, value) and _store(path, key, value):
        _MEMO[key] = value
    else:
        _STATS.not_stored += 1
    return value


def _passes(check, value) -> bool:
    if check is None:
        return True
    try:
        return bool(check(value))
    except Exception:  # noqa: BLE001 - a check that cannot run: the value is used, not stored
        return False
