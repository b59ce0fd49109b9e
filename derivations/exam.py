"""The whole exam as one job: the ``solve-all`` benchmark of ``gnc-sym solve --problem all --report``.

Issue 6 asks for the full report in under 60 s on a fresh compiled-code cache and under 10 s with
the cache warm (2 cores). Timings belong in a benchmark, not in unit tests: this scenario runs the
command twice in fresh processes, first with an empty cache folder, then with that folder warm,
and reports wall and CPU time of each (CPU time well above wall time is the OpenMP parts; wall time
well above CPU time means the machine was busy: the load average at the start is reported too).
A third fresh process, warm, times the stages (imports, each problem's ``solve``, the report) the
same way the command runs them, so that the next optimisation starts from a profile. Last, the
warm ``solve --problem all --json`` (issue 22: at most 3 s CPU, with the compiled-code and result
caches filled by the runs before) is timed three times, each beside ``python -c "import casadi,
numpy"`` (CPU time of the child, user + sys; medians, and their ratio).
"""
from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time

from gnc_sym.errors import GncError, ParameterError

#: What the ``gnc-sym`` console script runs (``console_main``: the command, then a fast exit).
_CLI = "from gnc_sym.cli import console_main; console_main()"

_STAGES = """
import json, sys, time
t0 = time.perf_counter(); out = {}
def lap(name):
    global t0
    now = time.perf_counter(); out[name] = now - t0; t0 = now
from gnc_sym import cli
from gnc_sym.report import write_report
mods = {n: cli.problem_module(n) for n in cli.PROBLEMS}
lap("imports")
res = {}
for n, m in mods.items():
    res[n] = m.solve({})
    lap("solve_" + n)
write_report(sys.argv[1], res)
lap("report")
print(json.dumps(out))
"""


def _children_cpu():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


class SolveAll:
    """``solve-all``: wall time of the full report, cold and warm compiled-code cache."""

    steps_apply = False   # it times whole reports: ``--steps`` is refused, not ignored

    def simulate(self, **_):
        """Refused: ``solve-all`` only times the report (``gnc-sym bench``), it simulates nothing."""
        raise ParameterError("scenario", "'solve-all' is a benchmark only (use gnc-sym bench)")

    def bench(self, steps=None):
        """Run ``gnc-sym solve --problem all --report DIR`` on a cold, then a warm cache (seconds)."""
        if steps is not None:
            raise ParameterError("steps", "does not apply to scenario 'solve-all'", steps)
        times, cpu = {}, {}
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ, GNC_SYM_CACHE=os.path.join(tmp, "cache"), MPLBACKEND="Agg")
            for label in ("cold_cache", "warm_cache"):
                out = os.path.join(tmp, label)
                c0, t0 = _children_cpu(), time.perf_counter()
                run = subprocess.run([sys.executable, "-c", _CLI, "solve", "--problem", "all",
                                      "--report", out], env=env, cwd=tmp,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                if run.returncode != 0:
                    raise GncError(f"solve-all: the report run failed: {run.stderr.strip()[-500:]}")
                times[label] = time.perf_counter() - t0
                cpu[label] = _children_cpu() - c0
            proc = subprocess.run([sys.executable, "-c", _STAGES, os.path.join(tmp, "stages")],
                                  check=True, env=env, cwd=tmp, capture_output=True, text=True)
            stages = json.loads(proc.stdout.strip().splitlines()[-1])
            json_cpu, base_cpu = [], []
            for _ in range(3):   # interleaved pairs: the same load for both
                for args, into in ((["-c", "import casadi, numpy"], base_cpu),
                                   (["-c", _CLI, "solve", "--problem", "all", "--json",
                                     "--quiet"], json_cpu)):
                    c0 = _children_cpu()
                    subprocess.run([sys.executable, *args], check=True, env=env, cwd=tmp,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                    into.append(_children_cpu() - c0)
        warm_json = sorted(json_cpu)[1]
        base = sorted(base_cpu)[1]
        return {"steps": 1, "dt": None, "final_state": {},
                "wall_s": times, "cpu_s": cpu, "warm_stages_s": stages,
                "warm_json_cpu_s": warm_json, "import_casadi_numpy_cpu_s": base,
                "warm_json_over_import": warm_json / base if base > 0 else None,
                "warm_json_cpu_target_s": 3.0,
                "cores": os.cpu_count(), "load_average_1min_at_start": load,
                "targets_s": {"cold_cache": 60.0, "warm_cache": 10.0},
                "within_targets": times["cold_cache"] < 60.0 and times["warm_cache"] < 10.0}


SCENARIOS = {"solve-all": SolveAll()}
