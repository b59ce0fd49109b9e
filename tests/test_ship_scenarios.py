"""ship-waypoints scenario, benchmark agreement, 1h mission and the autopilot C export.

Expected values are worked out independently: closed forms by hand (ERRATA 9), the steady turning
circle R = U/(K δ) (exam 1a), and the mission geometry; no timings are asserted.
"""
import math
import shutil
import subprocess

import numpy as np
import pytest

from gnc_sym import simulate as sim
from gnc_sym.derivations import ship_scenarios as sc
from gnc_sym.errors import DesignError, OutputExistsError, ParameterError
from gnc_sym.models import ship

HAVE_CC = shutil.which("cc") is not None or shutil.which("gcc") is not None


def test_pd_gains_exact_closed_forms():
    wn, Kp, Kd = sc.pd_gains(22.0, 0.1, 1.0, 0.3)
    assert wn == pytest.approx(0.3 / math.sqrt(math.sqrt(2) - 1), rel=1e-12)
    assert Kp == pytest.approx(19.8 * (1 + math.sqrt(2)), rel=1e-12)
    assert Kd == pytest.approx(132 / math.sqrt(math.sqrt(2) - 1) - 10, rel=1e-12)
    with pytest.raises(DesignError, match="zeta"):
        sc.pd_gains(22.0, 0.1, 0.1, 0.3)  # ERRATA 8: K_d < 0


def test_autopilot_law_by_hand():
    P = sc._resolve(None)
    # on a northbound path, 50 m to starboard, heading North, r = 0.001:
    # ψ_d = atan(-50/100); δ = -Kp (0 - ψ_d) - Kd r, then saturated at 35°
    d, psi_d, y = sc.autopilot_law([100.0, 50.0, 0.0, 0.001], (0, 0), (1000, 0), P["Kp"], P["Kd"],
                                   100.0, math.radians(35))
    assert y == pytest.approx(50.0) and psi_d == pytest.approx(math.atan(-0.5))
    raw = -P["Kp"] * (0 - math.atan(-0.5)) - P["Kd"] * 0.001
    assert d == pytest.approx(max(-math.radians(35), min(math.radians(35), raw)))
    # reversed (southbound) leg, ship on the path heading just across the ±π cut (-π + 0.01):
    # ssa makes the heading error +0.01 rad, not 2π - 0.01, so δ = -Kp * 0.01
    d, psi_d, _ = sc.autopilot_law([-10.0, 0.0, -math.pi + 0.01, 0.0], (0, 0), (-100, 0), 1.0,
                                   0.0, 100.0, 1.0)
    assert abs(psi_d) == pytest.approx(math.pi)
    assert d == pytest.approx(-0.01)


def test_generated_c_vm_and_numpy_loop_agree():
    P = sc._resolve(None)
    wpm = sc._waypoint_manager(P)
    n = 3000
    c = sc._run(wpm, P, n, backend="c")
    vm = sc._run(wpm, P, n, backend="vm")
    X_np, D_np = sc.numpy_loop(n)
    assert np.allclose(c.x, vm.x, rtol=1e-10, atol=1e-8)
    assert np.allclose(c.x, X_np, rtol=1e-9, atol=1e-7)
    assert np.allclose(c.outputs["delta"], D_np, atol=1e-9)
    if HAVE_CC:
        X_h, _ = sc.handwritten_c_loop(n)
        assert np.allclose(c.x, X_h, rtol=1e-9, atol=1e-7)


def test_bench_contract_keys():
    out = sc.bench(steps=500)
    assert {"steps", "dt", "final_state", "ns_per_step"} <= set(out)
    assert set(out["ns_per_step"]) == {"generated_c", "casadi_vm", "numpy_loop"}
    assert set(out["final_state"]) == {"N", "E", "psi", "r", "waypoint"}
    assert out["steps"] == 500 and out["dt"] == 0.1
    # 500 steps at 5 m/s along the first leg, starting on it: N ≈ 250 m, E ≈ 0
    assert out["final_state"]["N"] == pytest.approx(250.0, abs=1e-6)
    assert out["final_state"]["waypoint"] == 1


def test_mission_laps_the_square():
    s = sc.simulate(steps=17000)  # 1700 s; one lap of 8 km at 5 m/s takes 1600 s plus the corners
    # waypoints 1, 2, 3, 0 reached, heading for 1 again
    assert s["waypoints_reached"] == 4 and s["final_state"]["waypoint"] == 1
    assert s["max_abs_rudder"] <= math.radians(35) + 1e-12
    assert s["max_cross_track"] <= 100.0 + 1.0  # at most R after a switch


def test_simulate_outputs(tmp_path):
    csv, plots = tmp_path / "run.csv", tmp_path / "figs"
    s = sc.simulate(steps=200, out=csv, plots=plots)
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert data.shape == (201, 6)
    assert {p.name for p in plots.iterdir()} == {"track.png", "cross_track.png", "rudder.png"}
    with pytest.raises(OutputExistsError):
        sc.simulate(steps=10, out=csv)
    sc.simulate(steps=10, out=csv, force=True)
    with pytest.raises(ParameterError, match="'R'"):
        sc.simulate(steps=10, params={"R": 2500})
    with pytest.raises(ParameterError, match="'U'"):
        sc.simulate(steps=10, params={"U": 0})
    assert s["steps"] == 200


def test_steady_turning_radius_matches_closed_form():
    # exam 1a: U = 10 m/s, δ = 10°: R = U/(K δ) = 1800/π m
    m = ship.path_following()
    step = sim.rk4_step(m.f, 0.1)
    d = math.radians(10)
    n = 20000  # 2000 s: ~90 T of transient, then more than 5 full circles
    res = sim.simulate(step, [0, 0, 0, 0], n, params=[22.0, 0.1, 10.0], inputs=np.full(n, d),
                       state_names=m.state_names, dt=0.1)
    tail = res.x[-8000:]  # 800 s > one period 2π R/U ≈ 360 s
    radius = 0.5 * (tail[:, 0].max() - tail[:, 0].min())
    assert radius == pytest.approx(1800 / math.pi, rel=1e-4)
    assert tail[-1, 3] == pytest.approx(0.1 * d, rel=1e-9)


def test_run_mission_any_ship():
    for params in ({"T": 22.0, "K": 0.1, "U": 10.0}, {"T": 100.0, "K": 0.02, "U": 8.0},
                   {"T": 22.0, "K": -0.1, "U": 10.0}):
        r = sc.run_mission(params)
        assert r["finished"] and r["waypoints_reached"] == r["waypoints_total"] == 3
        R_turn = params["U"] / (abs(params["K"]) * math.radians(35))
        assert r["turning_radius"] == pytest.approx(R_turn)
        assert r["acceptance_radius"] < 2000 and r["lookahead"] > r["acceptance_radius"]
        assert len(r["t"]) == len(r["N"]) == len(r["y_e"])
    # ERRATA 11: the exam ship at 10 m/s with a short lookahead and a circle-only test misses
    bad = sc.run_mission({"T": 22.0, "K": 0.1, "U": 10.0, "Delta": 100.0, "R": 100.0,
                          "switching": "circle"})
    assert not bad["finished"] and bad["waypoints_reached"] < 3
    with pytest.raises(ParameterError, match="parameter .R.: must be shorter than every leg"):
        sc.run_mission({"T": 22.0, "K": 0.1, "U": 10.0, "R": 5000.0})


@pytest.mark.skipif(not (HAVE_CC and shutil.which("make")), reason="needs cc and make")
def test_exported_autopilot_prints_the_python_law(tmp_path):
    out = tmp_path / "ap"
    files = sc.export_autopilot(out)
    assert sorted(p.rsplit("/", 1)[1] for p in files) == sorted(
        ["ship_autopilot.c", "ship_autopilot.h", "Makefile", "example.c"])
    subprocess.run(["make", "-C", str(out)], check=True, capture_output=True)
    P = sc._resolve(None)
    cases = [
        (100.0, 50.0, 0.0, 0.001, 0, 0, 2000, 0),          # small correction
        (1990.0, 20.0, 1.5, 0.02, 2000, 0, 2000, 2000),    # eastbound leg
        (0.0, 1000.0, 3.1, 0.0, 0, 2000, 0, 0),            # westbound leg, heading near ±π
        (-500.0, 300.0, -3.0, -0.01, 2000, 2000, 0, 2000),  # southbound, saturated
    ]
    for case in cases:
        got = float(subprocess.run([str(out / "example"), *map(repr, map(float, case))],
                                   check=True, capture_output=True, text=True).stdout.split()[0])
        want = sc.autopilot_law(case[:4], case[4:6], case[6:8], P["Kp"], P["Kd"], P["Delta"],
                                P["delta_max"])[0]
        assert got == pytest.approx(want, abs=1e-12)
    with pytest.raises(OutputExistsError):
        sc.export_autopilot(out)
    sc.export_autopilot(out, force=True)


def test_symbolic_saturation_equals_the_model_clip():
    """The step's if_else saturation (inline C ternaries) gives ship.rudder_saturation's values."""
    import casadi as ca

    from gnc_sym.control import saturate

    d = ca.SX.sym("d")
    f = ca.Function("sat", [d], [saturate(d, math.radians(35))])
    for v in (-2.0, -math.radians(35), -0.3, -0.0, 0.0, 1e-9, 0.3, math.radians(35), 7.0):
        assert float(f(v)) == ship.rudder_saturation(v, math.radians(35))


def test_bench_agrees_on_a_run_shorter_than_one_block():
    out = sc.bench(steps=7)
    assert out["steps"] == 7 and out["numpy_steps"] == 7
    assert out["final_state"]["N"] == pytest.approx(3.5, abs=1e-9)


@pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler")
def test_second_simulate_with_other_steps_and_set_compiles_nothing(tmp_path):
    """Issue 9: N, the parameters and the acceptance radius are run-time values of the compiled
    loop: after one `simulate ship-waypoints`, another with other --steps and --set values adds no
    artefact to the (private) cache."""
    import os
    import sys
    env = dict(os.environ, GNC_SYM_CACHE=str(tmp_path / "cache"))
    cli = [sys.executable, "-c", "import sys; from gnc_sym.cli import main; sys.exit(main(sys.argv[1:]))"]
    first = subprocess.run(cli + ["simulate", "ship-waypoints", "--steps", "2000", "--json"],
                           capture_output=True, text=True, env=env, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    files = sorted(os.listdir(tmp_path / "cache"))
    assert files, "the first run compiled its loop into the cache"
    second = subprocess.run(cli + ["simulate", "ship-waypoints", "--steps", "7000", "--set", "R=150",
                                   "--set", "T=30", "--set", "Delta=200", "--json"],
                            capture_output=True, text=True, env=env, cwd=tmp_path)
    assert second.returncode == 0, second.stderr
    assert sorted(os.listdir(tmp_path / "cache")) == files
    import json
    a, b = json.loads(first.stdout), json.loads(second.stdout)
    assert a["steps"] == 2000 and b["steps"] == 7000 and a["final_state"] != b["final_state"]
