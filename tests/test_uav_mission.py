"""The uav-mission scenario (issue 25): the numbers to reach, the JSON contract and bad input.

The run is the compiled-once C of the composed loop (plant + autopilot + path manager); the
numbers are the issue's (calm air: every waypoint, settled cross-track < 2 m after each turn,
altitude within 2 m, no actuator saturated more than 5 % of the time; 5 m/s cross-wind and light
Dryden gusts: every waypoint, cross-track p95 < 10 m). The ground track is checked against the
path geometry independently: every flown point near a waypoint turn lies within a few metres of
the fillet circle worked by hand.
"""
import json
import math

import numpy as np
import pytest

from gnc_sym.cli import main
from gnc_sym.derivations import uav_mission as um


@pytest.fixture(scope="module")
def calm():
    return um.run()


@pytest.fixture(scope="module")
def windy():
    return um.run({"wind_e": 5.0, "gust": "light", "seed": 11})


def test_calm_air_numbers(calm):
    m = calm.metrics
    assert m["waypoints_reached"] == m["waypoints"] == len(um.WAYPOINTS) - 1
    assert len(m["settled_cross_track_m"]) == 3 and max(m["settled_cross_track_m"]) < 2.0
    assert m["max_altitude_error_m"] < 2.0
    assert max(m["saturated_fraction"].values()) <= 0.05
    assert m["max_roll_deg"] <= 30.0 + 1.0      # the roll command is limited to 30 deg


def test_calm_ground_track_follows_the_fillet_worked_by_hand(calm):
    # first turn: north leg to east leg at (1000, 0), R = 200: centre (800, 200), clockwise
    # from (800, 0) (angle -pi/2 seen from the centre) to (1000, 200) (angle 0)
    res = calm.result
    pn, pe = res["p_n"], res["p_e"]
    c = np.array([800.0, 200.0])
    ang = np.arctan2(pe - c[1], pn - c[0])
    on_arc = (pn > 800) & (pe < 200) & (ang > -math.pi / 2 + 0.2) & (ang < -0.2)
    d = np.hypot(pn[on_arc] - c[0], pe[on_arc] - c[1])
    assert on_arc.sum() > 100 and np.max(np.abs(d - 200.0)) < 2.0


def test_cross_wind_and_light_gusts_numbers(windy):
    m = windy.metrics
    assert m["waypoints_reached"] == m["waypoints"]
    assert m["p95_cross_track_m"] < 10.0
    # the wind is felt: the ground speed differs from the airspeed by up to the wind
    Vg, Va = np.asarray(windy.result["V_g"]), np.asarray(windy.result["V_a"])
    assert np.max(Vg - Va) > 3.0 and np.min(Vg - Va) < -1.0
    # and the gusts: the airspeed varies with a spread of the order of sigma_u = 1.06 m/s
    assert 0.2 < np.std(Va) < 1.5


def test_gains_and_poles_are_the_design_at_the_trim(calm):
    from gnc_sym import fixedwing as fw
    from gnc_sym.models.uav import trim, uav_model

    plant = uav_model()
    tr = trim(25.0, model=plant)
    des = fw.successive_loop_closure(fw.tf_coefficients_exact(plant, tr.x, tr.u), 25.0)
    for k, v in des.gains.items():
        assert calm.design.gains[k] == pytest.approx(v, rel=1e-12)


def test_cli_json_contract(capsys, tmp_path):
    rc = main(["simulate", "uav-mission", "--set", "wind_e=5", "--set", "gust=light", "--json",
               "--out", str(tmp_path / "m.csv")])
    out = capsys.readouterr()
    assert rc == 0
    d = json.loads(out.out)
    assert list(d) == ["simulate"]
    s = d["simulate"]
    assert set(s) == {"scenario", "params", "waypoints_reached", "max_cross_track_m",
                      "rms_cross_track_m", "max_altitude_error_m", "max_roll_deg",
                      "saturated_fraction", "gains", "poles"}
    assert s["scenario"] == "uav-mission" and s["params"]["gust"] == "light"
    assert s["params"]["wind_e"] == 5.0 and s["waypoints_reached"] == 4
    assert set(s["saturated_fraction"]) == {"delta_e", "delta_a", "delta_r", "delta_t"}
    assert {"k_p_phi", "k_d_phi", "k_p_chi", "k_i_chi", "k_p_theta", "k_d_theta", "k_p_h",
            "k_i_h", "k_p_V", "k_i_V"} <= set(s["gains"])
    assert {"roll", "course", "pitch", "altitude", "airspeed_throttle"} <= set(s["poles"])
    from gnc_sym.io import read_csv

    cols, units = read_csv(tmp_path / "m.csv")
    assert list(cols)[:4] == ["t", "p_n", "p_e", "h"] and "segment" in cols
    assert units["t"] == "s" and units["p_n"] == "m" and units["h"] == "m"
    # the file exists now: refused without --force, one line
    rc = main(["simulate", "uav-mission", "--out", str(tmp_path / "m.csv")])
    assert rc == 2 and "\n" not in capsys.readouterr().err.strip()


@pytest.mark.parametrize("sets, msg", [
    (["gust=strong"], "'gust': must be one of none, light, moderate"),
    (["wind_e=25"], "'wind_e': the wind speed 25 m/s must be below the airspeed Va = 25 m/s"),
    (["R=80"], "'R': must be >= the turn radius the roll limit allows"),
    (["Va=8"], "no wings-level trim at Va = 8 m/s"),
    (["k_orbit=-1"], "'k_orbit': must be > 0"),
    (["Vb=3"], "'Vb': unknown parameter of uav-mission"),
])
def test_cli_bad_input_one_line(capsys, sets, msg):
    args = ["simulate", "uav-mission"]
    for s in sets:
        args += ["--set", s]
    rc = main(args)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and msg in err, err


def test_fmu_of_the_mission_loop_equals_simulate(tmp_path, cache, monkeypatch):
    """The mission loop exported as a Co-Simulation FMU (FmuSystem.from_model) and run by fmpy
    equals gnc_sym's compiled simulate over 3 s (300 steps) in calm air."""
    fmpy = pytest.importorskip("fmpy")
    from gnc_sym import codegen, fmu

    if codegen.find_compiler() is None:
        pytest.skip("needs a C compiler")
    monkeypatch.setenv("GNC_SYM_CACHE", str(cache))
    path = tmp_path / "uav_mission.fmu"
    fmu.export_fmu(um.fmu_system(), path, kind="cs")
    res = fmpy.simulate_fmu(str(path), stop_time=3.0, output_interval=0.01)
    ref = um.run(steps=300).result
    for n in ("p_n", "p_e", "h", "u", "w", "phi", "theta", "psi", "q", "z_h", "z_V"):
        scale = max(1.0, np.abs(ref[n]).max())
        np.testing.assert_allclose(res[n], ref[n], rtol=0, atol=1e-9 * scale, err_msg=n)
    assert ref["p_n"][-1] > 70.0                  # it flew 3 s along the first leg


def test_montecarlo_over_gust_seeds(capsys):
    """gnc-sym montecarlo uav-mission: moderate gusts and a 5 m/s cross wind generated inside the
    compiled step, one seed per run: every run reaches the last leg, the worst path error stays
    below 10 m, and the runs differ (the seeds are felt)."""
    rc = main(["montecarlo", "uav-mission", "--runs", "6", "--seed", "3", "--json"])
    out = json.loads(capsys.readouterr().out)["montecarlo"]
    assert rc == 0 and out["runs"] == 6 and out["failed"] == 0
    m = out["metrics"]
    assert m["segment_final"]["p05"] == m["segment_final"]["max"] == len(um.setup().path) - 1
    assert m["max_cross_track_m"]["max"] < 10.0
    assert m["max_cross_track_m"]["max"] > m["max_cross_track_m"]["p05"]


def test_cli_text_summary(capsys):
    rc = main(["simulate", "uav-mission"])
    out = capsys.readouterr().out
    assert rc == 0 and "waypoints reached: 4 of 4" in out and "roll poles:" in out
    assert "sideslip" not in out          # the mission's rudder is the yaw damper (k_r, p_wo)
    assert "k_r = 0.2" in out


def test_plots_and_another_airspeed(capsys, tmp_path):
    """--plots writes the pilot's figures (a fresh folder); at Va = 30 m/s the design, trim and
    mission are derived again and the mission is flown as well."""
    rc = main(["simulate", "uav-mission", "--set", "Va=30", "--set", "R=250", "--json",
               "--plots", str(tmp_path / "figs")])
    d = json.loads(capsys.readouterr().out)["simulate"]
    assert rc == 0 and d["waypoints_reached"] == 4 and d["params"]["Va"] == 30.0
    assert max(d["saturated_fraction"].values()) <= 0.05
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == [
        "commands.png", "ground_track.png", "states.png"]
    rc = main(["simulate", "uav-mission", "--steps", "10"])
    assert rc == 2 and "'steps'" in capsys.readouterr().err
