"""Small I/O helpers shared by the CLI, the report and the derivations.

- :func:`to_jsonable`: numpy arrays -> nested lists (row-major), complex -> ``[re, im]``,
  SymPy expressions -> strings that ``sympy.sympify`` parses, as the CLI contract requires.
- :func:`resolve_params`: defaults + ``--set`` overrides, each checked against its domain.
- :func:`prepare_out_dir`: never write into a non-empty folder unless forced.
- :func:`check_output_file`, :func:`atomic_path`, :func:`atomic_write`, :func:`write_text_atomic`,
  :func:`savefig_atomic`, :func:`replace_tree`: files the user keeps are written whole or not at
  all (a temporary name in the same folder, then :func:`os.replace`), and every refusal is decided
  before the first byte (the house rule "Writing files users keep", docs/reliability.md).
- :class:`Result`: what a problem's ``solve`` returns — the answers (a dict) plus ``data``, the
  arrays behind the report's figures, which are never serialised.
"""
from __future__ import annotations

import contextlib
import math
import os
import shutil
import sys
from pathlib import Path

import numpy as np

from .errors import OutputExistsError, ParameterError
from .model import check_value


class Result(dict):
    """The answers of a problem's ``solve``: a dict (what the CLI serialises) with ``.data``.

    ``data`` holds what ``solve`` computed that the report needs but the JSON must not carry
    (trajectories, per-run errors of a Monte Carlo, ...), so that ``report(result)`` draws its
    figures from it instead of simulating again. It is an attribute, not a key: ``to_jsonable``,
    ``json`` and ``dict(result)`` see only the answers.
    """

    def __init__(self, *args, data=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.data = dict(data or {})

    def __reduce__(self):  # pickle/copy keep the data
        return (self.__class__, (dict(self),), {"data": self.data})


def _nonfinite_reason(v) -> str | None:
    """Why a value cannot be a JSON number (``None`` when it can)."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (float, np.floating)):
        return None
    v = float(v)
    if math.isnan(v):
        return "not a number (NaN)"
    if math.isinf(v):
        return f"{'+' if v > 0 else '-'}infinite: no finite value exists"
    return None


def to_jsonable(obj):
    """Convert results to JSON types: arrays to lists, complex to [re, im], SymPy to str.

    The output is strict JSON (RFC 8259 has no NaN or Infinity): a non-finite number becomes
    ``null``, and in a dict ``"<key>": null`` gets ``"<key>_reason"`` beside it (the producer's
    own reason when it gave one, else what the value was, e.g. "+infinite: no finite value exists").
    """
    sympy = sys.modules.get("sympy")   # a SymPy object exists only once SymPy is imported

    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            out[str(k)] = to_jsonable(v)
            why = _nonfinite_reason(v)
            if why is not None and f"{k}_reason" not in obj:
                out[f"{k}_reason"] = why
        return out
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (complex, np.complexfloating)):
        return [to_jsonable(float(obj.real)), to_jsonable(float(obj.imag))]
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if sympy is not None and isinstance(obj, sympy.MatrixBase):
        # before Basic: a mutable sympy.Matrix is not a sympy.Basic (it became its repr)
        return [[to_jsonable(e) for e in obj.row(i)] for i in range(obj.rows)]
    if sympy is not None and isinstance(obj, sympy.Basic):
        if obj.is_number and obj.is_real and not obj.free_symbols:
            return to_jsonable(float(obj))
        return str(obj)
    if obj is None or isinstance(obj, str):
        return obj
    if hasattr(obj, "as_dict"):
        return to_jsonable(obj.as_dict())
    return str(obj)


def resolve_params(spec, overrides=None, strict=True):
    """Merge ``overrides`` into the defaults of ``spec`` and check every value.

    ``spec`` maps name -> (default, domain, unit, doc) with domain as in
    :func:`gnc_sym.model.check_value`. Unknown names raise :class:`ParameterError` when strict.
    """
    overrides = dict(overrides or {})
    if strict:
        for k in overrides:
            if k not in spec:
                raise ParameterError(k, f"unknown parameter (known: {', '.join(spec)})")
    out = {}
    for name, (default, domain, *_rest) in spec.items():
        out[name] = check_value(name, overrides.get(name, default), domain)
    return out


def check_ranges(values, ranges):
    """Check that every value named in ``ranges`` lies in its physically sensible range.

    ``ranges`` maps name -> ``(lo, hi, unit, why)``: the rule is ``lo <= |v| <= hi`` (``lo = 0``
    admits zero; the sign is the domain's business, see :func:`resolve_params`). Values that are
    ``None`` (a default computed later) are skipped. Raises :class:`ParameterError` naming the
    parameter, the range with its unit and why, e.g. ``parameter 'T': must satisfy 0.001 <= |T|
    <= 1e+05 s (a ship's Nomoto time constant) (got 1e+300)``. Returns ``values``.
    """
    for name, (lo, hi, unit, why) in ranges.items():
        v = values.get(name)
        if v is None:
            continue
        if not (lo <= abs(v) <= hi):
            unit = f" {unit}" if unit else ""
            raise ParameterError(name, f"must satisfy {lo:g} <= |{name}| <= {hi:g}{unit} ({why})",
                                 v)
    return values


def memory_budget() -> int:
    """Bytes a run may use: half of this machine's physical memory (``$GNC_SYM_MEMORY`` bytes
    overrides it), so that a refused ``--steps`` is decided before any allocation."""
    env = os.environ.get("GNC_SYM_MEMORY")
    if env and env.strip().isdigit():
        return int(env)
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") // 2
    except (ValueError, OSError, AttributeError):
        return 4 * 2 ** 30


def check_steps(steps, bytes_per_step, max_steps=None, why=None, name="steps"):
    """Refuse a step count whose run cannot fit in memory (or exceeds ``max_steps``), by name.

    The memory a run needs is ``steps * bytes_per_step`` (the stored trajectory and the work
    arrays, as the scenario states it); the bound is :func:`memory_budget`. ``max_steps`` is a
    further cap, explained by ``why`` (e.g. the work of a Monte Carlo). ``None`` passes.
    Raises :class:`ParameterError` with the figures, e.g. ``parameter 'steps': must be <=
    46000000 here (1e+12 steps need about 250 TiB at 264 B per step; ...)``.
    """
    if steps is None:
        return None
    if isinstance(steps, bool) or int(steps) != steps or steps < 1:
        raise ParameterError(name, "must be an integer >= 1", steps)
    steps = int(steps)
    budget = memory_budget()
    limit = max(1, budget // max(int(bytes_per_step), 1))
    if steps > limit:
        need = steps * bytes_per_step
        raise ParameterError(name, f"must be <= {limit} on this machine ({steps} steps need about "
                             f"{_size(need)} at {int(bytes_per_step)} B per step; the budget is "
                             f"half the memory, {_size(budget)})", steps)
    if max_steps is not None and steps > max_steps:
        raise ParameterError(name, f"must be <= {int(max_steps)} ({why})" if why else
                             f"must be <= {int(max_steps)}", steps)
    return steps


#: Default limit of the estimated wall time of one command (s); ``$GNC_SYM_TIME_LIMIT`` overrides
#: it, an explicit ``--force-large`` (``force_large=True``) lifts it. The memory limit is never
#: lifted.
TIME_LIMIT_S = 600.0


def time_limit() -> float:
    """Seconds a command may be estimated to take (:data:`TIME_LIMIT_S` or
    ``$GNC_SYM_TIME_LIMIT``)."""
    env = os.environ.get("GNC_SYM_TIME_LIMIT", "").strip()
    try:
        v = float(env) if env else TIME_LIMIT_S
    except ValueError:
        v = TIME_LIMIT_S
    return v if v > 0 and math.isfinite(v) else TIME_LIMIT_S


def check_work(name, what, nbytes=0.0, seconds=0.0, force_large=False):
    """Refuse work whose memory or estimated time is beyond the limits, before it starts.

    ``nbytes``: memory the work needs (bound :func:`memory_budget`, never lifted); ``seconds``:
    its estimated wall time (bound :func:`time_limit`, lifted by ``force_large``). ``what``
    describes the work (e.g. "1e9 runs x 20 stored values"). Raises :class:`ParameterError`
    naming ``name`` with the estimate and the limit, e.g. ``parameter 'runs': 1e+09 runs x 5
    values need about 37.3 GiB; the limit is half the memory, 11.8 GiB``. Returns None.
    """
    budget = memory_budget()
    if not nbytes <= budget:
        raise ParameterError(name, f"{what} need about {_size(nbytes)}; the limit is half the "
                                   f"memory, {_size(budget)} ($GNC_SYM_MEMORY)")
    lim = time_limit()
    if not force_large and not seconds <= lim:
        raise ParameterError(name, f"{what} would take about {_duration(seconds)}; the limit is "
                                   f"{_duration(lim)} (--force-large / force_large=True lifts it; "
                                   "$GNC_SYM_TIME_LIMIT)")


def _duration(s) -> str:
    if not math.isfinite(s):
        return "forever"
    for unit, k in (("days", 86400), ("h", 3600), ("min", 60)):
        if s >= 2 * k:
            return f"{s / k:.3g} {unit}"
    return f"{s:.3g} s"


def _size(n) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024


def prepare_out_dir(path, force=False, create=True):
    """Create ``path`` if needed; refuse a non-empty folder unless ``force`` (returns a Path).

    A path that exists as a file is refused as a file; ``create=False`` only checks (nothing is
    written), so that a command can decide every refusal before it computes anything.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputExistsError(f"output '{p}' is a file, not a folder")
    if p.is_dir() and any(p.iterdir()) and not force:
        raise OutputExistsError(f"output folder '{p}' is not empty; pass force=True to write into it")
    if not p.exists():
        parent = _existing_ancestor(p)
        if not os.access(parent, os.W_OK):
            raise OutputExistsError(f"output folder '{p}' cannot be created ('{parent}' is not "
                                    "writable)")
    if create:
        p.mkdir(parents=True, exist_ok=True)
    return p


def _existing_ancestor(p: Path) -> Path:
    q = p.absolute().parent
    while not q.exists():
        q = q.parent
    return q


def refuse_existing_file(path, force=False):
    """Raise unless ``path`` can be written as a file: see :func:`check_output_file`."""
    check_output_file(path, force=force)


def check_output_file(path, force=False) -> Path:
    """Decide, before any work, whether ``path`` may be written as a file; returns it as a Path.

    Refused (:class:`OutputExistsError`, one line naming the path): an existing file without
    ``force``, a folder, a missing or unwritable parent folder.
    """
    p = Path(path)
    if p.is_dir():
        raise OutputExistsError(f"output '{p}' is a folder, not a file")
    if p.exists() and not force:
        raise OutputExistsError(f"file '{p}' exists; pass force=True to overwrite it")
    parent = p.absolute().parent
    if not parent.is_dir():
        raise OutputExistsError(f"cannot write '{p}': folder '{p.parent}' does not exist")
    if not os.access(parent, os.W_OK):
        raise OutputExistsError(f"cannot write '{p}': folder '{p.parent}' is not writable")
    return p


def _temp_name(p: Path) -> Path:
    # same folder (so os.replace is atomic), hidden, and ending like the target (matplotlib
    # infers the format from the suffix)
    return p.with_name(f".{p.stem}.tmp{os.getpid()}{p.suffix}")


@contextlib.contextmanager
def atomic_path(path, force=False):
    """Yield a temporary path beside ``path``; when the block ends normally, rename it onto
    ``path`` (:func:`os.replace`); on any exception (``KeyboardInterrupt`` too) delete it.

    The refusal (:func:`check_output_file`) is decided before the block runs. An ``OSError``
    names the final path, never the temporary one.
    """
    p = check_output_file(path, force=force)
    tmp = _temp_name(p)
    try:
        yield tmp
        os.replace(tmp, p)
    except OSError as e:
        raise OSError(e.errno, e.strerror or str(e), str(p)) from None
    finally:
        with contextlib.suppress(OSError):
            if tmp.exists():
                tmp.unlink()


@contextlib.contextmanager
def atomic_write(path, force=False, mode="w", **open_kwargs):
    """Open a temporary file beside ``path`` for writing; rename it onto ``path`` when the block
    ends normally, delete it otherwise (see :func:`atomic_path`). Yields the open file."""
    with atomic_path(path, force=force) as tmp:
        try:
            fh = open(tmp, mode, **open_kwargs)
        except OSError as e:
            raise OSError(e.errno, e.strerror, str(path)) from None
        with fh:
            yield fh


def write_text_atomic(path, text, force=False, encoding="utf-8") -> Path:
    """Write ``text`` to ``path`` whole or not at all (see :func:`atomic_write`)."""
    with atomic_write(path, force=force, encoding=encoding) as fh:
        fh.write(text)
    return Path(path)


def savefig_atomic(fig, path, force=False, **kwargs) -> Path:
    """``fig.savefig(path, **kwargs)`` through a temporary name: a PNG exists complete or not at
    all."""
    with atomic_path(path, force=force) as tmp:
        fig.savefig(tmp, **kwargs)
    return Path(path)


def replace_tree(src, dest, last=()) -> Path:
    """Move the files of folder ``src`` (built completely beforehand) into folder ``dest``.

    A missing ``dest`` becomes ``src`` in one :func:`os.rename`; into an existing folder every file
    is moved with :func:`os.replace` (each one whole), the names in ``last`` after all others (a
    manifest written last marks the folder complete). ``src`` is removed.
    """
    src, dest = Path(src), Path(dest)
    if not dest.exists():
        try:
            os.rename(src, dest)
            return dest
        except OSError:   # e.g. another file system: file by file
            dest.mkdir(parents=True, exist_ok=True)
    # an existing folder (maybe someone's working folder) is never removed: file by file
    files = sorted((p for p in src.rglob("*") if p.is_file()),
                   key=lambda p: (p.relative_to(src).as_posix() in last, str(p)))
    for f in files:
        target = dest / f.relative_to(src)
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(f, target)
    shutil.rmtree(src, ignore_errors=True)
    return dest


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True      # exists, someone else's
    return True


def sweep_stale_staging(dest) -> list:
    """Remove the staging folders ``.<name>.tmp<PID>`` beside ``dest`` whose process has died
    (a SIGKILLed run cannot clean up after itself); returns the removed paths. Folders of
    living processes, and anything not named so, are left alone."""
    import re

    d = Path(dest).absolute()
    pat = re.compile(rf"^\.{re.escape(d.name)}\.tmp(\d+)$")
    removed = []
    try:
        entries = list(d.parent.iterdir())
    except OSError:
        return removed
    for q in entries:
        m = pat.match(q.name)
        if m and q.is_dir() and not q.is_symlink() and int(m.group(1)) != os.getpid() \
                and not _pid_alive(int(m.group(1))):
            shutil.rmtree(q, ignore_errors=True)
            removed.append(q)
    return removed


def file_mode(base: int = 0o666) -> int:
    """The permissions a new file gets here: ``base`` less the process umask (0644 for the
    usual umask 022), for files written through :func:`tempfile.mkstemp` (mode 0600)."""
    mask = os.umask(0)
    os.umask(mask)
    return base & ~mask


@contextlib.contextmanager
def staging_dir(dest):
    """Yield a hidden temporary folder beside ``dest`` (same file system); it is removed if the
    block fails, so an interrupted run leaves nothing under a final name."""
    d = Path(dest).absolute()
    parent = d.parent
    parent.mkdir(parents=True, exist_ok=True)
    sweep_stale_staging(d)
    tmp = parent / f".{d.name}.tmp{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        tmp.mkdir()
    except OSError as e:
        raise OSError(e.errno, e.strerror, str(dest)) from None
    try:
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def read_csv(path):
    """Read a table written by :meth:`gnc_sym.simulate.SimResult.to_csv` back by name.

    The header's columns are ``name`` or ``name [unit]``; returns ``(columns, units)`` with
    ``columns`` a dict name -> numpy array (one value per row) and ``units`` a dict name -> unit
    (``""`` where the header gives none).
    """
    import csv

    with open(path, newline="") as fh:
        head = next(csv.reader(fh))
    names, units = [], {}
    for col in head:
        col = col.strip()
        if col.endswith("]") and " [" in col:
            n, _, u = col[:-1].partition(" [")
        else:
            n, u = col, ""
        names.append(n)
        units[n] = u
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: data[:, i].copy() for i, n in enumerate(names)}, units
