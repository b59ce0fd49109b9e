"""Command line: ``gnc-sym solve | simulate | codegen | bench`` and the commands plugged in.

The contract (``DESIGN.md``): user errors exit with status 2 and one line on stderr naming the
parameter and the rule, never a traceback; ``--json`` prints one JSON object on stdout.

Further subcommands come from the derivations modules named ``cli_*.py`` (thin modules that import
their heavy parts inside ``run``, so that every CLI start stays fast): such a module defines
``COMMANDS = {name: Command(help, add_arguments, run)}`` (see :class:`Command` and
docs/PROTOCOL.md); the CLI adds them to its parser without knowing them.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import json
import os
import sys
import time

from .errors import GncError, ParameterError

class Command:
    """A subcommand plugged in by a derivations module through its ``COMMANDS`` dict.

    Parameters
    ----------
    help : str
        One line for ``gnc-sym --help``.
    add_arguments : callable
        ``add_arguments(parser)`` adds the subcommand's arguments to its argparse parser.
    run : callable
        ``run(args) -> int`` does the work; raises :class:`gnc_sym.errors.GncError` for user errors
        (exit 2, one line).
    """

    def __init__(self, help, add_arguments, run):
        self.help, self.add_arguments, self.run = help, add_arguments, run


def _since_start():
    """(wall, CPU) seconds of this process so far: its start-up before the command runs."""
    cpu = time.process_time()
    try:   # Linux: the process start time from /proc
        with open(f"/proc/{os.getpid()}/stat") as fh:
            ticks = int(fh.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as fh:
            up = float(fh.read().split()[0])
        wall = up - ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        wall = cpu
    return wall, cpu


def print_json(obj):
    """Print ``obj`` as one JSON object on stdout (via :func:`gnc_sym.io.to_jsonable`)."""
    from .io import to_jsonable

    json.dump(to_jsonable(obj), sys.stdout, indent=1)
    sys.stdout.write("\n")


def _discover_problems():
    """Problem numbers of the derivation modules ``gnc_sym.derivations.problem<N>`` (not imported)."""
    import pkgutil

    import gnc_sym.derivations as d

    nums = [m.name[len("problem"):] for m in pkgutil.iter_modules(d.__path__)
            if m.name.startswith("problem") and m.name[len("problem"):].isdigit()]
    return tuple(sorted(nums, key=int))


PROBLEMS = _discover_problems()


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one line with exit status 2."""

    def error(self, message):
        self.exit(2, f"gnc-sym: error: {message}\n")


def problem_module(n):
    """The derivation module of problem ``n`` (``gnc_sym.derivations.problem<n>``)."""
    return importlib.import_module(f"gnc_sym.derivations.problem{n}")


def _registries(attr, prefix=""):
    """Merge ``attr`` dicts (SCENARIOS, CODEGEN, COMMANDS) of the derivations modules that have one
    (only the modules whose name starts with ``prefix``). Imports every such module; to find one
    entry by name use :func:`_lookup`, which imports only the module that declares it."""
    out = {}
    for name in _registry_modules(attr, prefix):
        mod = importlib.import_module(f"gnc_sym.derivations.{name}")
        out.update(getattr(mod, attr, {}) or {})
    return out


def _registry_modules(attr, prefix=""):
    """Names of the derivations modules (starting with ``prefix``) that may define ``attr``: those
    whose source has a line starting with ``<attr> =`` (a module without one defines no registry;
    the source is read as text, nothing is imported)."""
    import pkgutil

    import gnc_sym.derivations as d

    out = []
    for info in pkgutil.iter_modules(d.__path__):
        if not info.name.startswith(prefix):
            continue
        text = _module_text(d.__path__, info.name)
        if text is None or _registry_line(attr).search(text):
            out.append(info.name)
    return out


def _registry_line(attr):
    """A line that binds ``attr`` at module level (``SCENARIOS = ...``, ``SCENARIOS: dict = ...``)."""
    import re

    return re.compile(rf"^{attr}\s*(:[^=\n]*)?=", re.M)


def _module_text(paths, name):
    for base in paths:
        path = os.path.join(base, f"{name}.py")
        if os.path.exists(path):
            with open(path, encoding="utf-8") as fh:
                return fh.read()
    return None   # not a plain source file (a package, a compiled module): import it to know


def _declared_keys(text, attr):
    """The string keys of a top-level ``<attr> = {"name": ..., ...}`` dict literal in module
    source ``text`` (parsed with :mod:`ast`, not executed), or ``None`` when it is not one."""
    import ast

    m = _registry_line(attr).search(text)
    if m is None:
        return None
    lines = text[m.start():].splitlines()
    stmt = [lines[0]]
    for line in lines[1:]:   # the statement's continuation lines are indented or close it
        if line[:1] in (" ", "\t", "}", ")", "]") or not line.strip():
            stmt.append(line)
        else:
            break
    try:
        node = ast.parse("\n".join(stmt)).body[0]
    except (SyntaxError, IndexError):
        return None
    if not (isinstance(node, ast.Assign) and isinstance(node.value, ast.Dict)):
        return None
    keys = [k.value if isinstance(k, ast.Constant) and isinstance(k.value, str) else None
            for k in node.value.keys]
    return None if None in keys else keys


def _registry_index(attr, prefix=""):
    """``{entry name: module name}`` of the ``attr`` registries, read from the modules' source
    (:func:`_declared_keys`); a module whose registry is not a literal dict is imported instead."""
    import gnc_sym.derivations as d

    index = {}
    for name in _registry_modules(attr, prefix):
        text = _module_text(d.__path__, name)
        keys = _declared_keys(text, attr) if text is not None else None
        if keys is None:
            mod = importlib.import_module(f"gnc_sym.derivations.{name}")
            keys = list(getattr(mod, attr, {}) or {})
        for k in keys:
            index.setdefault(k, name)
    return index


def _lookup(attr, name, prefix=""):
    """Entry ``name`` of the ``attr`` registries, importing only the module that declares it
    (so that ``gnc-sym simulate ship-waypoints`` imports neither SymPy nor the FMU code); an
    unknown name is a ParameterError listing the known ones."""
    index = _registry_index(attr, prefix)
    if name not in index:
        raise ParameterError("scenario", f"must be one of {', '.join(sorted(index))}", name)
    mod = importlib.import_module(f"gnc_sym.derivations.{index[name]}")
    registry = getattr(mod, attr, {}) or {}
    if name not in registry:   # declared in the text but not kept at import: look everywhere
        return _scenario(name, _registries(attr, prefix))
    return registry[name]


def parse_sets(items, text=()):
    """Parse ``NAME=VALUE`` items: numbers become floats, a value starting with ``[`` (a matrix
    such as ``M=[[1,0,0],[0,1,0],[0,0,1]]``) is passed on as text for its problem to parse and
    check, and so is the value of a name in ``text`` (a word such as ``gust=light``, checked by
    its scenario). A malformed item is a ParameterError."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise ParameterError(item, "must be given as NAME=VALUE")
        name, value = item.split("=", 1)
        name = name.strip()
        if value.strip().startswith("[") or name in text:
            out[name] = value.strip()
            continue
        try:
            out[name] = float(value)
        except ValueError:
            raise ParameterError(name, "must be a number", value) from None
    return out


def _known(mod):
    """Parameter names a problem accepts: ``PARAMS`` (numbers), ``MATRIX_PARAMS`` (matrices) and
    the old spellings in ``ALIASES``."""
    return {**mod.PARAMS, **getattr(mod, "MATRIX_PARAMS", {}), **getattr(mod, "ALIASES", {})}


def split_params(sets, problems):
    """Give each problem the ``--set`` values it knows; a name no selected problem knows is an error."""
    per = {n: {} for n in problems}
    for name, val in sets.items():
        owners = [n for n in problems if name in _known(problem_module(n))]
        if isinstance(val, str):
            bad = [n for n in owners if name not in getattr(problem_module(n), "MATRIX_PARAMS", {})]
            if bad:
                raise ParameterError(name, "must be a number", val)
        if not owners:
            known = sorted({k for n in problems for k in _known(problem_module(n))})
            raise ParameterError(name, f"unknown parameter (known: {', '.join(known)})")
        for n in owners:
            per[n][name] = val
    return per


#: Wall and CPU seconds of each problem's solve (its module's import included) in this process,
#: filled by :func:`solve_all` (``gnc-sym solve --profile`` prints them).
PROFILE: dict = {}


def _import_baseline_cpu():
    """CPU seconds (user + sys) of ``python -c "import casadi, numpy"`` in a fresh process: the
    floor of any gnc_sym command, measured beside the command it is compared with."""
    import resource
    import subprocess

    def children():
        r = resource.getrusage(resource.RUSAGE_CHILDREN)
        return r.ru_utime + r.ru_stime

    c0 = children()
    subprocess.run([sys.executable, "-c", "import casadi, numpy"], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return children() - c0


def _print_profile(t_start):
    """``--profile``: where ``solve`` spent its time, on stderr (start-up, each problem, the
    compiled-code and result caches' hits, and the total against the import of casadi and
    numpy alone)."""
    from . import codegen, resultcache

    st = codegen.stats()
    rs = resultcache.stats()
    wall = time.perf_counter() - t_start[0]
    cpu = time.process_time() - t_start[1]
    rows = [("start-up (imports, parser)", t_start[2], t_start[3])]
    rows += [(f"problem {n}", w, c) for n, (w, c) in PROFILE.items()]
    print("profile (s):     wall      cpu", file=sys.stderr)
    for label, w, c in rows:
        print(f"  {label:<28}{w:8.3f} {c:8.3f}", file=sys.stderr)
    print(f"  {'total':<28}{wall + t_start[2]:8.3f} {cpu + t_start[3]:8.3f}", file=sys.stderr)
    print(f"  compiled libraries: {st.compiles} compiled, {st.cache_hits} from the cache, "
          f"{st.fallbacks} on the CasADi VM", file=sys.stderr)
    state = "" if resultcache.enabled() else " (GNC_SYM_RESULT_CACHE=off)"
    print(f"  results: {rs.hits} from the cache (verified), {rs.computed} computed, "
          f"{rs.rejected} rejected{state}", file=sys.stderr)
    total = cpu + t_start[3]
    try:
        base = _import_baseline_cpu()
        print(f"  cpu {total:.3f} s = {total / base:.1f}x python -c 'import casadi, numpy' "
              f"({base:.3f} s, measured now)", file=sys.stderr)
    except Exception:   # noqa: BLE001 - the profile never fails a run
        pass


def solve_all(problems, sets):
    """Solve the selected problems; returns one merged result dict (``params`` merged too)."""
    from .io import to_jsonable

    from . import progress

    per = split_params(sets, problems)
    merged, params, results = {}, {}, {}
    for n in progress.steps(problems, desc="solve", unit="problem"):
        w0, c0 = time.perf_counter(), time.process_time()
        res = problem_module(n).solve(per[n])
        PROFILE[n] = (time.perf_counter() - w0, time.process_time() - c0)
        results[n] = res
        params.update(res.get("params", {}))
        merged.update({k: v for k, v in res.items() if k != "params"})
    merged["params"] = params
    return to_jsonable(merged), results


def cmd_solve(args):
    """``gnc-sym solve``: answer the selected problems (text, ``--json`` or ``--report DIR``)."""
    t_start = (time.perf_counter(), time.process_time(), *_since_start())
    problems = PROBLEMS if args.problem == "all" else (args.problem,)
    sets = parse_sets(args.set)
    if args.report:
        from .io import prepare_out_dir

        prepare_out_dir(args.report, force=args.force, create=False)  # refuse before any work
    merged, results = solve_all(problems, sets)
    if args.report:
        from .report import write_report

        path = write_report(args.report, results, force=args.force)
        print(f"report written to {path}", file=sys.stderr)
    if getattr(args, "profile", False):
        _print_profile(t_start)
    if args.json:
        json.dump(merged, sys.stdout, indent=1)
        sys.stdout.write("\n")
    elif not args.report:
        for n in problems:
            from .report import presentation_module

            print(presentation_module(n).text(results[n]))
    return 0


def _scenario(name, registry):
    if name not in registry:
        raise ParameterError("scenario", f"must be one of {', '.join(sorted(registry))}", name)
    return registry[name]


def _check_steps(sc, steps, name):
    """``--steps`` against the memory the scenario's run needs (its ``bytes_per_step``, 1 KiB if
    it states none) and its own cap (``max_steps``, ``max_steps_why``); before any work."""
    from .io import check_steps

    if steps is not None and getattr(sc, "steps_apply", True) is False:
        raise ParameterError("steps", f"does not apply to scenario '{name}' (choose another "
                             "--scenario or drop --steps)", steps)
    check_steps(steps, getattr(sc, "bytes_per_step", 1024), getattr(sc, "max_steps", None),
                getattr(sc, "max_steps_why", None))


def cmd_simulate(args):
    """``gnc-sym simulate SCENARIO``: run a closed loop; CSV with ``--out``, PNGs with ``--plots``."""
    sc = _lookup("SCENARIOS", args.scenario)
    if args.steps is not None and args.steps <= 0:
        raise ParameterError("steps", "must be > 0", args.steps)
    _check_steps(sc, args.steps, args.scenario)
    from . import progress

    with progress.bar(desc=f"simulate {args.scenario}", unit="run"):   # elapsed time, after 2 s
        summary = sc.simulate(steps=args.steps, out=args.out, plots=args.plots, force=args.force,
                              params=parse_sets(args.set, getattr(sc, "text_params", ())))
    from .io import to_jsonable

    if args.json:
        json.dump(to_jsonable(summary), sys.stdout, indent=1)
        sys.stdout.write("\n")
    elif getattr(sc, "text", None) is not None:     # the scenario's own text summary
        print(sc.text(summary))
    else:
        for k, v in to_jsonable(summary).items():
            print(f"{k}: {v}")
    return 0


def cmd_codegen(args):
    """``gnc-sym codegen TARGET --out DIR``: standalone C of a control law (refuses a non-empty DIR)."""
    fn = _lookup("CODEGEN", args.target)
    files = fn(args.out, force=args.force)
    for f in files:
        print(f)
    return 0


def cmd_bench(args):
    """``gnc-sym bench``: each scenario as generated C, CasADi VM and numpy loop, in one run."""
    from .io import to_jsonable

    scen = ({args.scenario: _lookup("SCENARIOS", args.scenario)} if args.scenario
            else _registries("SCENARIOS"))
    names = [args.scenario] if args.scenario else sorted(
        n for n, s in scen.items() if hasattr(s, "bench"))
    if args.steps is not None and args.steps <= 0:
        raise ParameterError("steps", "must be > 0", args.steps)
    from . import progress

    for n in names:   # every refusal before the first benchmark runs
        sc = _scenario(n, scen)
        if not hasattr(sc, "bench"):
            raise ParameterError("scenario", f"'{n}' has no benchmark")
        _check_steps(sc, args.steps, n)
    out = {}
    for n in progress.steps(names, desc="bench", unit="scenario"):
        sc = _scenario(n, scen)
        t0 = time.perf_counter()
        out[n] = sc.bench(steps=args.steps)
        if not args.json:
            print(f"{n}: {json.dumps(to_jsonable(out[n]))}  ({time.perf_counter() - t0:.1f} s)")
    if args.json:
        json.dump(to_jsonable(out), sys.stdout, indent=1)
        sys.stdout.write("\n")
    return 0


#: The subcommands :func:`build_parser` defines itself (the others come from ``cli_*`` modules).
BUILTIN_COMMANDS = ("solve", "simulate", "codegen", "bench")


def build_parser(argv=None):
    """The argparse parser of the ``gnc-sym`` command (subcommands per the DESIGN.md contract).

    With ``argv`` (the arguments about to be parsed) whose command is one of
    :data:`BUILTIN_COMMANDS`, the plugged-in subcommands are left out: their ``cli_*`` modules
    are then not imported (0.015 s of every ``simulate``); ``None`` builds the whole parser."""
    p = _Parser(prog="gnc-sym", description="Symbolic and optimisation-based GNC design for ships "
                                             "and small UAVs: solve the exam from the models.")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)

    s = sub.add_parser("solve", help="solve the exam's problems from the models")
    s.add_argument("--problem", default="all", choices=PROBLEMS + ("all",))
    s.add_argument("--set", action="append", metavar="NAME=VALUE", default=[])
    s.add_argument("--json", action="store_true")
    s.add_argument("--report", metavar="DIR")
    s.add_argument("--force", action="store_true", help="write into a non-empty report folder")
    s.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    s.add_argument("--profile", action="store_true",
                   help="print where the time went (start-up, each problem, compiles) on stderr")
    s.set_defaults(func=cmd_solve)

    s = sub.add_parser("simulate", help="run a closed-loop scenario")
    s.add_argument("scenario")
    s.add_argument("--steps", type=int)
    s.add_argument("--out", metavar="CSV", help="write the trajectory as CSV")
    s.add_argument("--plots", metavar="DIR", help="folder for the PNG figures")
    s.add_argument("--set", action="append", metavar="NAME=VALUE", default=[])
    s.add_argument("--force", action="store_true", help="overwrite existing output files")
    s.add_argument("--json", action="store_true")
    s.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    s.set_defaults(func=cmd_simulate)

    s = sub.add_parser("codegen", help="export a control law as standalone C")
    s.add_argument("target")
    s.add_argument("--out", required=True, metavar="DIR")
    s.add_argument("--force", action="store_true", help="write into a non-empty folder")
    s.set_defaults(func=cmd_codegen)

    s = sub.add_parser("bench", help="benchmark generated C, the CasADi VM and a numpy loop")
    s.add_argument("--scenario")
    s.add_argument("--steps", type=int)
    s.add_argument("--json", action="store_true")
    s.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    s.set_defaults(func=cmd_bench)

    command_word = next((a for a in argv if not a.startswith("-")), None) if argv else None
    if command_word in BUILTIN_COMMANDS:
        return p
    for name, command in sorted(_registries("COMMANDS", prefix="cli_").items()):
        s = sub.add_parser(name, help=command.help)
        command.add_arguments(s)
        s.set_defaults(func=command.run)
    return p


class _Diagnostics:
    """Hold back what a command prints on stderr while it runs: Python warnings (numpy, CasADi,
    cvxpy) and C-level output on file descriptor 2 (CasADi's ``WARNING(...)`` notices, OpenMP).
    :meth:`release` re-emits them when the command succeeded; after a refusal they are dropped,
    so the error is exactly one line."""

    def __enter__(self):
        import tempfile
        import warnings

        self._warn_ctx = warnings.catch_warnings(record=True)
        self.warnings = self._warn_ctx.__enter__()
        sys.stderr.flush()
        self._py_stderr = sys.stderr   # CasADi's Python wheel prints its notices through it
        sys.stderr = io.StringIO()
        self._file = tempfile.TemporaryFile()
        try:
            self._saved = os.dup(2)
            os.dup2(self._file.fileno(), 2)
        except OSError:   # no fd 2 (embedded use): capture the Python warnings only
            self._saved = None
        from . import progress

        # progress bars go to the terminal's own stderr, not into what is held back
        self._bars = None
        if self._saved is not None:
            try:
                self._bars = os.fdopen(os.dup(self._saved), "w", buffering=1)
            except OSError:
                self._bars = None
        progress.set_stream(self._bars or self._py_stderr)
        return self

    def __exit__(self, *exc):
        held, sys.stderr = sys.stderr, self._py_stderr
        self._held = held.getvalue()
        try:
            sys.stderr.flush()
        except (OSError, ValueError):
            pass
        if self._saved is not None:
            os.dup2(self._saved, 2)
            os.close(self._saved)
        from . import progress

        progress.set_stream(None)
        if self._bars is not None:
            self._bars.close()
        self._warn_ctx.__exit__(None, None, None)
        return False

    def release(self):
        """Write the held-back output and warnings to stderr (after ``__exit__``)."""
        import warnings

        self._file.seek(0)
        text = self._file.read().decode("utf-8", "replace")
        self._file.close()
        for part in (text, self._held):
            if part:
                sys.stderr.write(part)
        for w in self.warnings:   # as they would have been issued (the filters apply)
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        sys.stderr.flush()

    def drop(self):
        self._file.close()


def _one_line(text):
    """A message as one line (a multi-line message is joined with '; ')."""
    return "; ".join(part.strip() for part in str(text).splitlines() if part.strip())


def _stderr_if_closed():
    """Give a process started with its stderr closed (``gnc-sym ... 2>&-``) the null device at
    descriptor 2 and a ``sys.stderr`` on it, before anything is written or opened.

    Python sets ``sys.stderr`` to ``None`` when file descriptor 2 is closed at start-up, so
    every diagnostic (the one error line, the held-back notices) would fail with an
    ``AttributeError`` before the command ran; and the next file opened would take descriptor 2
    and receive CasADi's C-level notices (the daemon rule: keep 0, 1 and 2 open, W. R.
    Stevens, *Advanced Programming in the UNIX Environment*, "Daemon Coding Rules").
    """
    if sys.stderr is not None:
        return
    try:
        os.fstat(2)
    except OSError:   # closed: the null device there (and at 0 too when that was closed as well)
        os.dup2(os.open(os.devnull, os.O_WRONLY), 2)
    # as Python's own: line-buffered, on descriptor 2 (never closing it)
    sys.stderr = open(2, "w", buffering=1, closefd=False)


def main(argv=None):
    """Entry point of the ``gnc-sym`` console script; returns the exit status.

    A user error (:class:`GncError`, an unusable output path) exits with status 2 and exactly one
    line on stderr: warnings and C-level prints of the computation are held back while it runs
    and shown only when it succeeds (:class:`_Diagnostics`); ``GNC_SYM_STDERR=live`` lets them
    through as they happen. Progress bars (:mod:`gnc_sym.progress`) are drawn on the terminal's
    own stderr meanwhile. Ctrl-C exits with 130 and one line. A closed stderr is replaced by
    the null device first (:func:`_stderr_if_closed`).
    """
    _stderr_if_closed()
    args = build_parser(sys.argv[1:] if argv is None else argv).parse_args(argv)
    if getattr(args, "quiet", False):
        from . import progress

        progress.set_quiet(True)
    diag = _Diagnostics()
    error, status = None, 0
    live = os.environ.get("GNC_SYM_STDERR") == "live"   # progress bars as they happen
    with contextlib.nullcontext() if live else diag:
        try:
            status = args.func(args)
        except GncError as e:
            msg = e.cli_message() if hasattr(e, "cli_message") else str(e)
            error, status = _one_line(msg), 2
        except BrokenPipeError:  # e.g. `gnc-sym solve | head`: the reader left, not an error of ours
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            status = 0
        except OSError as e:
            # an output path that cannot be written (missing folder, a file where a folder is
            # wanted, no permission) is a user error: one line naming the path
            where = f" '{e.filename}'" if getattr(e, "filename", None) else ""
            error, status = f"cannot use{where}: {e.strerror or e}", 2
        except KeyboardInterrupt:
            error, status = "interrupted", 130
        except SystemExit as e:   # the command's own sys.exit: its status, as sys.exit means it
            status = 0 if e.code is None else e.code if isinstance(e.code, int) else 1
            if not isinstance(e.code, (int, type(None))):
                error = _one_line(e.code)
        except Exception as e:  # noqa: BLE001 - a bug: one line unless GNC_SYM_DEBUG asks for more
            if os.environ.get("GNC_SYM_DEBUG"):
                raise
            error = (f"internal error {type(e).__name__}: {_one_line(e)[:300]} (a bug in gnc_sym; "
                     "GNC_SYM_DEBUG=1 shows the traceback)")
            status = 1
    if live:
        pass
    elif error is None:
        diag.release()
    else:
        diag.drop()
    if error is not None:
        print(f"gnc-sym: error: {error}", file=sys.stderr)
    return status


def console_main():
    """Entry point of the ``gnc-sym`` console script: :func:`main`, then a fast exit.

    Once the command is done, its output flushed and the ``atexit`` handlers run (temporary
    folders, logging), the process ends with ``os._exit``: the interpreter's teardown of every
    module and object (SymPy's class graph, CasADi's objects) is skipped, about 0.2 s of CPU
    after a ``solve``, 0.05 s after a ``simulate``; the same as Instagram's
    ``atexit.register(os._exit, 0)``. The ordinary exit is kept when another thread still runs
    (it would be joined), when flushing fails (a closed pipe reports as usual), and with
    ``GNC_SYM_FAST_EXIT=0``. :func:`main` itself (for tests and embedding) returns as before.
    """
    import threading

    status = main()
    if (os.environ.get("GNC_SYM_FAST_EXIT", "").strip().lower() in ("0", "no", "off", "false")
            or threading.active_count() > 1):
        sys.exit(status)
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):
        sys.exit(status)
    import atexit

    atexit._run_exitfuncs()   # what Python runs at exit before the teardown; then no teardown
    # sys.exit's meaning of the status: None is success, an int is itself, anything else 1
    os._exit(0 if status is None else status if isinstance(status, int) else 1)


if __name__ == "__main__":  # pragma: no cover
    # `python -m gnc_sym.cli`: the ordinary exit (runpy may run this inside another program,
    # which console_main's os._exit would end); the console script has the fast one
    sys.exit(main())
