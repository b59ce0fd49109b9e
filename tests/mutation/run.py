#!/usr/bin/env python3
"""Mutation testing of the gnc_sym engine and models: does the suite notice realistic bugs?

Each mutant is one small, realistic bug (a sign, a weight, an off-by-one, a dropped term) written
as exact text replacements in one source file. For every mutant the script

1. takes a fresh copy of the working tree in a temporary folder, laid out as the installed package
   (``gnc_sym/``, ``gnc_sym/models/``, ``gnc_sym/derivations/``) plus ``tests/`` and
   ``pyproject.toml``; the checkout itself is never modified;
2. applies the replacements (each ``old`` text must occur exactly once, or the mutant is reported
   as STALE: the source moved on and the list needs updating);
3. runs only the test files that should notice it, ``pytest -x -q``, with ``PYTHONPATH`` pointing
   at the copy (checked: ``gnc_sym`` must import from the copy, not from the editable install) and
   a compiled-code cache of its own;
4. reports KILLED (a test failed or errored) or SURVIVED (every test passed).

Before the mutants the unmutated copy runs the union of all test files once (the baseline must
pass, or the kill counts mean nothing).

Usage (from the top of a checkout, in the project's virtual environment)::

    python tests/mutation/run.py              # every mutant, then the kill rate
    python tests/mutation/run.py --list       # the mutants and their test files
    python tests/mutation/run.py --only rk4-weights lqr-sign
    python tests/mutation/run.py --json report.json
    python tests/mutation/run.py --only joseph-short-form --tests test_estimation.py  # other tests

Not collected by pytest (the file is not named test_*.py) and not part of CI: a whole run takes
several minutes. docs/testing.md records the last measured kill rate.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# checkout folder -> folder in the installed layout
LAYOUT = {"gnc_sym": "pkg/gnc_sym", "models": "pkg/gnc_sym/models",
          "derivations": "pkg/gnc_sym/derivations", "tests": "tests"}


@dataclass
class Mutant:
    id: str
    file: str                      # path in the checkout, e.g. "gnc_sym/design.py"
    edits: list                    # [(old, new), ...], each old exactly once in the file
    tests: list                    # test files (in tests/) that must notice it
    what: str = ""
    result: dict = field(default_factory=dict)


M = Mutant
MUTANTS = [
    # ---------------------------------------------------------------- simulate
    M("rk4-weights", "gnc_sym/simulate.py",
      [("return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)",
        "return x + h / 6 * (k1 + 2 * k2 + k3 + 2 * k4)")],
      ["test_simulate.py"], "RK4 weights 1-2-1-2 instead of 1-2-2-1"),
    M("rk4-stage", "gnc_sym/simulate.py",
      [("k3 = f_of_x(x + h / 2 * k2)", "k3 = f_of_x(x + h / 2 * k1)")],
      ["test_simulate.py"], "third RK4 stage evaluated from k1"),
    # ---------------------------------------------------------------- design
    M("lqr-sign", "gnc_sym/design.py",
      [("K = np.linalg.solve(R, B.T @ S)\n    E = np.linalg.eigvals(A - B @ K)\n    return K, S, E",
        "K = -np.linalg.solve(R, B.T @ S)\n    E = np.linalg.eigvals(A + B @ K)\n    return K, S, E")],
      ["test_linear_design.py", "test_second_opinion.py"], "LQR gain for u = +Kx"),
    M("bandwidth-formula", "gnc_sym/design.py",
      [("a = 1 - 2 * zeta**2", "a = 1 - zeta**2")],
      ["test_linear_design.py"], "omega_n from bandwidth with 1 - zeta^2"),
    M("bandwidth-3dB", "gnc_sym/design.py",
      [("drop=1 / np.sqrt(2)", "drop=10 ** (-3 / 20)")],
      ["test_linear_design.py", "test_problem1.py"], "-3.000 dB instead of 1/sqrt(2)"),
    M("ackermann-row", "gnc_sym/design.py",
      [("e[-1] = 1.0", "e[0] = 1.0")],
      ["test_linear_design.py", "test_second_opinion.py"], "Ackermann with the first unit row"),
    M("pbh-axis", "gnc_sym/linear.py",
      [("if lam.real >= -tol * max(1.0, abs(lam)):", "if lam.real > 0:")],
      ["test_linear_design.py"], "PBH test skips modes on the imaginary axis"),
    M("van-loan-term", "gnc_sym/linear.py",
      [("V[:n, :n], V[:n, n:], V[n:, n:] = -sys.A, G @ Qc @ G.T, sys.A.T",
        "V[:n, :n], V[:n, n:], V[n:, n:] = sys.A, G @ Qc @ G.T, sys.A.T")],
      ["test_linear_design.py", "test_second_opinion.py"], "Van Loan block with +A"),
    M("van-loan-phi", "gnc_sym/linear.py",
      [("Qd = Phi2 @ F[:n, n:]", "Qd = F[:n, n:]")],
      ["test_linear_design.py", "test_second_opinion.py"], "Q_d without the Phi factor"),
    M("c2d-gamma", "gnc_sym/linear.py",
      [("M[:n, :n], M[:n, n:] = sys.A, sys.B", "M[:n, :n], M[:n, n:] = sys.A, sys.B * 0.5")],
      ["test_linear_design.py", "test_second_opinion.py"], "ZOH input matrix halved"),
    # ---------------------------------------------------------------- lyapunov
    M("certificate-always-verifies", "gnc_sym/lyapunov.py",
      [("ok = pd and margin <= tol", "ok = True")],
      ["test_linear_design.py"], "re-verification of the solver's P always passes"),
    M("certificate-pd-ignored", "gnc_sym/lyapunov.py",
      [("ok = pd and margin <= tol", "ok = margin <= tol")],
      ["test_linear_design.py"], "re-verification forgets P > 0"),
    # ---------------------------------------------------------------- kinematics
    M("ssa-range-numeric", "gnc_sym/kinematics.py",
      [("out = np.mod(a + np.pi, 2 * np.pi) - np.pi", "out = np.mod(a, 2 * np.pi)")],
      ["test_kinematics.py"], "ssa to [0, 2 pi)"),
    M("ssa-range-symbolic", "gnc_sym/kinematics.py",
      [("return angle - 2 * ca.pi * ca.floor((angle + ca.pi) / (2 * ca.pi))",
        "return angle - 2 * ca.pi * ca.floor(angle / (2 * ca.pi))")],
      ["test_kinematics.py"], "symbolic ssa to [0, 2 pi)"),
    M("Rzyx-sign", "gnc_sym/kinematics.py",
      [("[-sth, cth * sphi, cth * cphi],", "[sth, cth * sphi, cth * cphi],")],
      ["test_kinematics.py"], "R_31 = +sin(theta)"),
    M("Tzyx-sign", "gnc_sym/kinematics.py",
      [("[0, cphi, -sphi],", "[0, cphi, sphi],")],
      ["test_kinematics.py"], "T_23 = +sin(phi)"),
    M("Smtrx-transposed", "gnc_sym/kinematics.py",
      [("return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])",
        "return np.array([[0, a[2], -a[1]], [-a[2], 0, a[0]], [a[1], -a[0], 0]])")],
      ["test_kinematics.py"], "S(a) = -a x"),
    # ---------------------------------------------------------------- guidance
    M("los-lookahead-sign", "gnc_sym/guidance.py",
      [("return ssa(chi_p + ca.atan(-y_e / Delta))", "return ssa(chi_p + ca.atan(y_e / Delta))"),
       ("return ssa(_f(chi_p) + math.atan(-_f(y_e) / Delta))",
        "return ssa(_f(chi_p) + math.atan(_f(y_e) / Delta))")],
      ["test_guidance.py"], "LOS steers away from the path"),
    M("los-proportional-sign", "gnc_sym/guidance.py",
      [("return ca.atan(-Kp * y_e)", "return ca.atan(Kp * y_e)"),
       ("return math.atan(-_f(Kp) * _f(y_e))", "return math.atan(_f(Kp) * _f(y_e))")],
      ["test_guidance.py"], "proportional LOS with +Kp"),
    M("cross-track-sign", "gnc_sym/guidance.py",
      [("s, y_e = dN * c + dE * s_, -dN * s_ + dE * c", "s, y_e = dN * c + dE * s_, dN * s_ - dE * c")],
      ["test_guidance.py"], "cross-track error positive to port"),
    M("acceptance-radius", "gnc_sym/guidance.py",
      [("tests.append((b[0] - N) ** 2 + (b[1] - E) ** 2 <= self.R ** 2)",
        "tests.append((b[0] - N) ** 2 + (b[1] - E) ** 2 <= self.R)")],
      ["test_guidance.py"], "circle of acceptance compares a squared distance with R"),
    M("last-waypoint-off-by-one", "gnc_sym/guidance.py",
      [("hit = ca.logic_and(hit, k <= self.n - 1)", "hit = ca.logic_and(hit, k <= self.n - 2)"),
       ("hit = hit and int(round(_f(k))) <= self.n - 1", "hit = hit and int(round(_f(k))) <= self.n - 2")],
      ["test_guidance.py"], "the last waypoint is never reached"),
    M("along-track-test", "gnc_sym/guidance.py",
      [("tests.append(s >= L - self.R)", "tests.append(s >= L + self.R)")],
      ["test_guidance.py"], "along-track switch R past the waypoint"),
    # ---------------------------------------------------------------- estimation
    M("innovation-variance", "gnc_sym/estimation.py",
      [("s = ca.mtimes(hi.T, Ph) + r[i]\n", "s = ca.mtimes(hi.T, Ph) + 2 * r[i]\n")],
      ["test_estimation.py", "test_kalman_update.py"], "innovation variance with 2r"),
    M("joseph-short-form", "gnc_sym/estimation.py",
      [("P = _sym(ca.mtimes([IKH, P, IKH.T]) + r[i] * ca.mtimes(K, K.T))",
        "P = _sym(ca.mtimes(IKH, P))")],
      ["test_estimation.py", "test_kalman_update.py"], "Joseph form replaced by (I - K h^T) P"),
    M("joseph-noise-term", "gnc_sym/estimation.py",
      [("P = _sym(ca.mtimes([IKH, P, IKH.T]) + r[i] * ca.mtimes(K, K.T))",
        "P = _sym(ca.mtimes([IKH, P, IKH.T]))")],
      ["test_estimation.py", "test_kalman_update.py"], "Joseph form without K r K^T"),
    M("ud-pivot-update", "gnc_sym/estimation.py",
      [("dn[j] = d[j] * a_old / a", "dn[j] = d[j] * a / a_old")],
      ["test_kalman_update.py"], "UD: d_j scaled by alpha_j/alpha_{j-1}"),
    M("ud-gain-accumulation", "gnc_sym/estimation.py",
      [("b[i] = b[i] + Uij * v[j]", "b[i] = b[i] + Un[i][j] * v[j]")],
      ["test_kalman_update.py"], "UD: gain accumulated with the updated U"),
    M("ud-factor-order", "gnc_sym/estimation.py",
      [("dj = P[j, j] - sum((U[j][k] ** 2 * d[k] for k in range(j + 1, n)), 0)",
        "dj = P[j, j] - sum((U[j][k] * d[k] for k in range(j + 1, n)), 0)")],
      ["test_kalman_update.py"], "UD factorisation pivot without the square"),
    M("van-loan-series", "gnc_sym/estimation.py",
      [("X = ca.mtimes(A, X) + ca.mtimes(X, A.T)", "X = ca.mtimes(A, X)")],
      ["test_estimation.py"], "series Q_d without the X A^T term"),
    M("discretise-factorial", "gnc_sym/estimation.py",
      [("c = h ** (k + 1) / math.factorial(k + 1)", "c = h ** (k + 1) / math.factorial(k)")],
      ["test_estimation.py"], "Gamma/Q_d series coefficient h^(k+1)/k!"),
    M("ldl-pivot", "gnc_sym/estimation.py",
      [("d[j] = P[j, j] - sum((L[j][k] ** 2 * d[k] for k in range(j)), 0)",
        "d[j] = P[j, j] - sum((L[j][k] * d[k] for k in range(j)), 0)")],
      ["test_estimation.py"], "LDL pivot without the square"),
    M("luenberger-sign", "gnc_sym/estimation.py",
      [("fh = ca.substitute(f + ca.mtimes(ca.DM(L), y - h), model.x, xh)",
        "fh = ca.substitute(f + ca.mtimes(ca.DM(L), h - y), model.x, xh)")],
      ["test_estimation.py"], "observer correction with the wrong sign"),
    # ---------------------------------------------------------------- backstepping
    M("lie-derivative-sign", "gnc_sym/backstepping.py",
      [("    alpha, x, f = _casadi_args(alpha, x, f)\n    return ca.jtimes(alpha, x, f)",
        "    alpha, x, f = _casadi_args(alpha, x, f)\n    return -ca.jtimes(alpha, x, f)")],
      ["test_backstepping.py"], "Lie derivative with the wrong sign"),
    # ---------------------------------------------------------------- models
    M("nomoto-sign", "models/ship.py",
      [("m.set_dynamics(r=(K * d_eff - r) / T)", "m.set_dynamics(r=(K * d_eff + r) / T)")],
      ["test_ship_models.py"], "Nomoto: T r' = K delta + r"),
    M("uav-lift-slope", "models/uav.py",
      [('lin = P["C_L0"] + P["C_Lalpha"] * alpha', 'lin = P["C_L0"] + 1.1 * P["C_Lalpha"] * alpha')],
      ["test_uav_trim.py"], "lift slope 10 % too large (the second guard alone, not test_uav.py)"),
    M("uav-gravity", "models/uav.py",
      [("grav = Rzyx(phi, theta, psi).T @ ca.vertcat(0, 0, g)",
        "grav = Rzyx(phi, theta, psi).T @ ca.vertcat(0, 0, -g)")],
      ["test_uav_trim.py"], "gravity pointing up (the second guard alone, not test_uav.py)"),
    M("uav-propeller", "models/uav.py",
      [('* ((P["k_motor"] * dt) ** 2 - Va ** 2), 0, 0)', '* ((P["k_motor"] * dt) ** 2), 0, 0)')],
      ["test_uav_trim.py"], "propeller force without the -V_a^2 term"),
    # ---------------------------------------------------------------- derivations
    M("bryson-weight", "derivations/problem1.py",
      [("q, R = 1.0 / y_e_max**2, 1.0 / delta_max**2", "q, R = 1.0 / y_e_max, 1.0 / delta_max**2")],
      ["test_problem1.py"], "Bryson's rule q = 1/y_e_max (not squared)"),
]


def _files(root):
    out = subprocess.run(["git", "-C", str(root), "ls-files", "--cached", "--others",
                          "--exclude-standard"], capture_output=True, text=True, check=True)
    return [f for f in out.stdout.splitlines() if f.split("/")[0] in LAYOUT or f == "pyproject.toml"]


def _dest(rel):
    top, _, rest = rel.partition("/")
    return "pyproject.toml" if rel == "pyproject.toml" else f"{LAYOUT[top]}/{rest}"


def make_copy(root, tmp):
    for rel in _files(root):
        src = root / rel
        if not src.is_file():
            continue
        dst = tmp / _dest(rel)
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst)


def _env(tmp):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tmp / "pkg")
    env["GNC_SYM_CACHE"] = str(tmp / "cache")
    env.pop("PYTEST_ADDOPTS", None)
    return env


def check_imports_from_copy(tmp):
    code = ("import gnc_sym, gnc_sym.models.uav, gnc_sym.derivations.problem1 as p; "
            "print(gnc_sym.__file__); print(gnc_sym.models.uav.__file__); print(p.__file__)")
    out = subprocess.run([sys.executable, "-c", code], env=_env(tmp), cwd=tmp,
                         capture_output=True, text=True, check=True).stdout.split()
    bad = [p for p in out if not Path(p).resolve().is_relative_to(tmp.resolve())]
    if bad:
        raise SystemExit(f"mutation: the copy is not what gets imported ({bad[0]}); "
                         "is an installed gnc_sym ahead of PYTHONPATH?")


def run_tests(tmp, tests, timeout):
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
           *[f"tests/{t}" for t in tests]]
    t0 = time.monotonic()
    try:
        p = subprocess.run(cmd, env=_env(tmp), cwd=tmp, capture_output=True, text=True,
                           timeout=timeout)
        rc, tail = p.returncode, (p.stdout.strip().splitlines() or [""])[-1]
    except subprocess.TimeoutExpired:
        rc, tail = -1, f"timeout after {timeout} s"
    return rc, tail, time.monotonic() - t0


def apply(tmp, mut):
    path = tmp / _dest(mut.file)
    text = path.read_text()
    for old, new in mut.edits:
        if text.count(old) != 1:
            return None
        text = text.replace(old, new)
    original = path.read_text()
    path.write_text(text)
    return path, original


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--only", nargs="+", metavar="ID", help="run only these mutants")
    ap.add_argument("--tests", nargs="+", metavar="FILE",
                    help="run these test files (in tests/) instead of each mutant's own list")
    ap.add_argument("--timeout", type=float, default=900.0, help="per mutant (s)")
    ap.add_argument("--json", metavar="FILE", help="write the results as JSON")
    ap.add_argument("--force", action="store_true", help="overwrite the --json file")
    ap.add_argument("--no-baseline", action="store_true", help="skip the unmutated run")
    args = ap.parse_args(argv)
    if args.json and Path(args.json).exists() and not args.force:
        ap.error(f"{args.json} exists (use --force to overwrite)")
    muts = MUTANTS
    if args.only:
        unknown = sorted(set(args.only) - {m.id for m in MUTANTS})
        if unknown:
            ap.error(f"unknown mutant(s): {', '.join(unknown)}")
        muts = [m for m in MUTANTS if m.id in args.only]
    if args.tests:
        muts = [Mutant(m.id, m.file, m.edits, list(args.tests), m.what) for m in muts]
    if args.list:
        for m in muts:
            print(f"{m.id:30s} {m.file:26s} {' '.join(m.tests):40s} {m.what}")
        return 0
    # the Python here must be the one with gnc_sym's dependencies (the project's venv)
    with tempfile.TemporaryDirectory(prefix="gnc_sym_mutation_") as td:
        tmp = Path(td)
        make_copy(ROOT, tmp)
        check_imports_from_copy(tmp)
        if not args.no_baseline:
            union = sorted({t for m in muts for t in m.tests})
            rc, tail, dt = run_tests(tmp, union, args.timeout * 2)
            print(f"baseline (unmutated) {'passes' if rc == 0 else 'FAILS'} in {dt:.0f} s: {tail}",
                  flush=True)
            if rc != 0:
                print("mutation: the unmutated suite fails; fix that first", file=sys.stderr)
                return 1
        for m in muts:
            applied = apply(tmp, m)
            if applied is None:
                m.result = {"status": "STALE", "detail": "a replaced text is not in the source "
                                                         "exactly once", "seconds": 0.0}
            else:
                path, original = applied
                try:
                    rc, tail, dt = run_tests(tmp, m.tests, args.timeout)
                finally:
                    path.write_text(original)
                m.result = {"status": "SURVIVED" if rc == 0 else "KILLED", "detail": tail,
                            "seconds": round(dt, 1)}
            r = m.result
            print(f"{r['status']:8s} {m.id:30s} {r['seconds']:6.1f} s  {m.what}  [{r['detail']}]",
                  flush=True)
    done = [m for m in muts if m.result["status"] != "STALE"]
    killed = [m for m in done if m.result["status"] == "KILLED"]
    stale = [m.id for m in muts if m.result["status"] == "STALE"]
    rate = len(killed) / len(done) if done else float("nan")
    print(f"\nkilled {len(killed)} of {len(done)} mutants ({100 * rate:.0f} %)"
          + (f"; stale (update the list): {', '.join(stale)}" if stale else ""))
    survived = [m.id for m in done if m.result["status"] == "SURVIVED"]
    if survived:
        print("survived: " + ", ".join(survived))
    if args.json:
        out = Path(args.json)
        tmpname = out.with_name(out.name + ".tmp")
        tmpname.write_text(json.dumps({"killed": len(killed), "total": len(done), "stale": stale,
                                       "mutants": [{"id": m.id, "file": m.file, "what": m.what,
                                                    "tests": m.tests, **m.result} for m in muts]},
                                      indent=1))
        os.replace(tmpname, out)
    return 0 if not survived and not stale else 3


if __name__ == "__main__":
    sys.exit(main())
