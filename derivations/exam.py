"""The whole exam as one job: the ``solve-all`` benchmark of ``gnc-sym solve --problem all --report``.

Issue 6 asks for the full report in under 60 s on a fresh compiled-code cache and under 10 s with
the cache warm (2 cores). Timings belong in a benchmark, not in unit tests: this scenario runs the
command twice in fresh processes, first with an empty cache folder, then with that folder warm.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

from gnc_sym.errors import ParameterError


class SolveAll:
    """``solve-all``: wall time of the full report, cold and warm compiled-code cache."""

    def simulate(self, **_):
        raise ParameterError("scenario", "'solve-all' is a benchmark only (use gnc-sym bench)")

    def bench(self, steps=None):
        """Run ``gnc-sym solve --problem all --report DIR`` on a cold, then a warm cache (seconds)."""
        times = {}
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ, GNC_SYM_CACHE=os.path.join(tmp, "cache"), MPLBACKEND="Agg")
            for label in ("cold_cache", "warm_cache"):
                out = os.path.join(tmp, label)
                t0 = time.perf_counter()
                subprocess.run([sys.executable, "-c", "import sys; from gnc_sym.cli import main; "
                                "sys.exit(main(sys.argv[1:]))", "solve", "--problem", "all",
                                "--report", out], check=True, env=env, cwd=tmp,
                               stdout=subprocess.DEVNULL)
                times[label] = time.perf_counter() - t0
        return {"steps": 1, "dt": None, "final_state": {},
                "wall_s": times, "targets_s": {"cold_cache": 60.0, "warm_cache": 10.0},
                "within_targets": times["cold_cache"] < 60.0 and times["warm_cache"] < 10.0}


SCENARIOS = {"solve-all": SolveAll()}
