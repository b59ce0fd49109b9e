"""The command-line contract: exit 2 with one line naming the parameter and the rule; no traceback;
no file overwritten without --force. Runs the installed console script in a clean folder (most
refusals through ``cli.main`` in the test process: see PROCESS_CASES)."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

_beside = Path(sys.executable).with_name("gnc-sym")
EXE = str(_beside) if _beside.exists() else shutil.which("gnc-sym")


def run(args, cwd):
    assert EXE, "the gnc-sym console script is not installed"
    return subprocess.run([EXE, *args], capture_output=True, text=True, cwd=cwd, timeout=600)


#: the refusals also run through the installed console script, one of each command
PROCESS_CASES = {("solve", "--problem", "1", "--set", "T=-1"),
                 ("solve", "--problem", "1", "--set", "T"),               # argparse's own exit
                 ("solve", "--problem", "3", "--set", "M=[[0,0,0],[0,1,0],[0,0,1]]"),
                 ("simulate", "no-such-scenario"),
                 ("codegen", "no-such-target", "--out", "x")}


@pytest.mark.parametrize("args,needle", [
    (["solve", "--problem", "1", "--set", "T=-1"], "'T': must be > 0"),
    (["solve", "--problem", "1", "--set", "K=0"], "'K': must be != 0"),
    (["solve", "--problem", "1", "--set", "U=0"], "'U': must be > 0"),
    (["solve", "--problem", "1", "--set", "zeta=0"], "'zeta': must be > 0"),
    (["solve", "--problem", "1", "--set", "omega_b=-0.3"], "'omega_b': must be > 0"),
    (["solve", "--problem", "1", "--set", "T=abc"], "'T': must be a number"),
    (["solve", "--problem", "1", "--set", "bogus=1"], "'bogus': unknown parameter"),
    (["solve", "--problem", "1", "--set", "T"], "NAME=VALUE"),
    (["solve", "--problem", "1", "--set", "T=1e20"], "'T': must satisfy 0.001 <= |T|"),
    (["solve", "--problem", "1", "--set", "delta_deg=200"], "'delta_deg': must be within the rudder"),
    (["solve", "--problem", "1", "--set", "U=0.001"], "'U': too slow for this mission"),
    (["solve", "--problem", "1", "--set", "zeta=0.1"], "zeta"),
    (["solve", "--problem", "2", "--set", "k1=0"], "'k1': must be > 0"),
    (["solve", "--problem", "2", "--set", "Va=-3"], "'Va': must be > 0"),
    (["solve", "--problem", "3", "--set", "var_gnss=-1"], "'var_gnss': must be > 0"),
    (["solve", "--problem", "3", "--set", "theta=1.5707963267948966"], "theta"),
    (["solve", "--problem", "3", "--set", "M=[[0,0,0],[0,1,0],[0,0,1]]"], "'M': must be nonsingular"),
    (["solve", "--problem", "3", "--set", "M=[[1,0],[0,1]]"], "'M': must be a 3x3 matrix"),
    (["solve", "--problem", "3", "--set", "D=[[1,0],[0,1]]"], "'D': must be a 3x3 matrix"),
    (["solve", "--problem", "1", "--set", "T=[[1]]"], "'T': must be a number"),
    (["simulate", "no-such-scenario"], "'scenario'"),
    (["codegen", "no-such-target", "--out", "x"], "'scenario'"),
])
def test_user_errors_are_one_line_exit_2(args, needle, tmp_path, cli_here):
    # the rule's message comes from the library: cli.main in this process checks it; the
    # console script's own exit status and stderr are checked on one refusal of each command
    # (PROCESS_CASES), so that the other cases skip a Python start-up each
    p = run(args, tmp_path) if tuple(args) in PROCESS_CASES else cli_here(args)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert needle in lines[0]
    assert "Traceback" not in p.stderr


def test_solve_json_problem1_is_one_object(tmp_path):
    p = run(["solve", "--problem", "1", "--json"], tmp_path)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert {"1a", "1c", "1f", "params"} <= set(out)
    assert out["params"]["T"] == 22.0


def test_report_refuses_non_empty_folder(tmp_path):
    d = tmp_path / "rep"
    d.mkdir()
    (d / "mine.txt").write_text("keep me")
    p = run(["solve", "--problem", "4", "--report", str(d)], tmp_path)
    assert p.returncode == 2 and "--force" in p.stderr
    assert (d / "mine.txt").read_text() == "keep me"


def test_codegen_refuses_non_empty_folder(tmp_path):
    d = tmp_path / "c"
    d.mkdir()
    (d / "keep.c").write_text("int x;")
    p = run(["codegen", "ship-autopilot", "--out", str(d)], tmp_path)
    assert p.returncode == 2 and "--force" in p.stderr
    assert (d / "keep.c").read_text() == "int x;"


def test_unusable_output_paths_are_one_line_errors(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    for args in (["simulate", "ship-waypoints", "--steps", "5", "--out", str(tmp_path / "no" / "dir" / "x.csv")],
                 ["codegen", "ship-autopilot", "--out", str(f)]):
        p = run(args, tmp_path)
        assert p.returncode == 2, p.stderr
        assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr
    assert f.read_text() == "x"


def test_full_report_covers_every_sub_question(tmp_path):
    import re

    d = tmp_path / "rep"
    p = run(["solve", "--problem", "all", "--report", str(d)], tmp_path)
    assert p.returncode == 0, p.stderr
    md = (d / "report.md").read_text()
    subs = [f"{n}{c}" for n, cs in (("1", "abcdefgh"), ("2", "abcdef"), ("3", "abcdef"),
                                    ("4", "abcde")) for c in cs]
    for s in subs:
        assert re.search(rf"^###\s+{s}\b", md, re.M), f"report has no section {s}"
    links = re.findall(r"\]\((figures/[^)]+\.png)\)", md)
    assert len(links) >= 5
    for link in links:
        assert (d / link).stat().st_size > 1000, link
    assert "ERRATA" in md
    sol = json.loads((d / "solution.json").read_text())
    assert set(subs) - {"1g"} <= set(sol)
    # a second run into the same folder is refused without --force, and allowed with it
    again = run(["solve", "--problem", "4", "--report", str(d)], tmp_path)
    assert again.returncode == 2 and "--force" in again.stderr
    forced = run(["solve", "--problem", "4", "--report", str(d), "--force"], tmp_path)
    assert forced.returncode == 0, forced.stderr


@pytest.mark.parametrize("scenario,steps,figs", [("uav-altitude", 300, 1), ("ins-kf", 2000, 2),
                                                 ("ship-waypoints", 2000, 1)])
def test_simulate_scenarios_write_csv_and_figures_and_refuse_overwrite(scenario, steps, figs,
                                                                        tmp_path):
    import csv

    args = ["simulate", scenario, "--steps", str(steps), "--out", "run.csv", "--plots", "figs",
            "--json"]
    p = run(args, tmp_path)
    assert p.returncode == 0, p.stderr
    json.loads(p.stdout)
    rows = list(csv.reader(open(tmp_path / "run.csv")))
    # header, then one row a stored sample: x0 and N steps (ins-kf stores N IMU samples from t0)
    assert rows[0][0] in ("t", "t [s]") and len(rows) - 1 in (steps, steps + 1)
    assert all(v == v for v in map(float, rows[-1]))               # finite numbers, no NaN
    assert len(list((tmp_path / "figs").glob("*.png"))) >= figs
    again = run(args, tmp_path)
    assert again.returncode == 2 and "--force" in again.stderr


@pytest.mark.parametrize("scenario,steps", [("ship-waypoints", 2000), ("uav-altitude", 200),
                                            ("ins-kf", 1000)])
def test_bench_contract_keys(scenario, steps, tmp_path):
    p = run(["bench", "--scenario", scenario, "--steps", str(steps), "--json"], tmp_path)
    assert p.returncode == 0, p.stderr
    b = json.loads(p.stdout)[scenario]
    assert b["steps"] == steps and b["dt"] > 0 and b["final_state"]
    assert set(b["ns_per_step"]) == {"generated_c", "casadi_vm", "numpy_loop"}
    assert all(v > 0 for v in b["ns_per_step"].values())


def test_codegen_uav_altitude_builds_with_werror(tmp_path):
    p = run(["codegen", "uav-altitude", "--out", str(tmp_path / "d")], tmp_path)
    assert p.returncode == 0, p.stderr
    build = subprocess.run(["make", "-C", str(tmp_path / "d")], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    assert "-Werror" in (tmp_path / "d" / "Makefile").read_text()
    assert (tmp_path / "d" / "example").exists()
