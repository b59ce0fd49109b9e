"""derivations/mariner.py: the refusals decided before any computation, against the rules worked
by hand (the rudder limit of 40 deg, its reach time rudder/rate + 4 T_delta, the integer rules,
the IMO limits by L/U) -- fast tests for the Mariner study's mutation session (docs/testing.md);
the manoeuvres themselves are checked against solve_ivp in tests/test_mariner.py.
"""
import math

import pytest

from gnc_sym.errors import ParameterError

mariner = pytest.importorskip("gnc_sym.derivations.mariner")


def test_rudder_up_to_the_40_degree_limit_is_accepted_and_beyond_refused():
    own, mp = mariner.check_params("turning-circle", {"rudder_deg": 40.0})
    assert own == {"rudder_deg": 40.0, "h": 0.1} and mp == {}
    for bad in (40.001, 0.0, -5.0):
        with pytest.raises(ParameterError, match="parameter 'rudder_deg'"):
            mariner.check_params("turning-circle", {"rudder_deg": bad})
    # the limit follows the model's delta_max (in rad): 30 deg
    with pytest.raises(ParameterError, match="must be in \\(0, 30\\] deg"):
        mariner.check_params("turning-circle", {"rudder_deg": 31.0,
                                                "delta_max": math.radians(30.0)})
    own, mp = mariner.check_params("turning-circle", {"rudder_deg": 30.0,
                                                      "delta_max": math.radians(30.0)})
    assert mp == {"delta_max": pytest.approx(math.radians(30.0))}


def test_the_rudder_must_reach_its_command_within_120_s():
    # reach = radians(35) / rate + 4 T_delta; T_delta = 1 s: rate = 0.6109 / 116 = 0.005266 rad/s
    limit = math.radians(35.0) / (120.0 - 4.0)
    mariner.check_params("turning-circle", {"rudder_deg": 35.0, "delta_dot_max": limit * 1.001})
    with pytest.raises(ParameterError, match="parameter 'delta_dot_max, T_delta'.*about 120 s"):
        mariner.check_params("turning-circle", {"rudder_deg": 35.0,
                                                "delta_dot_max": limit * 0.999})
    # T_delta = 25 s: 4 * 25 = 100 s of servo, 20 s left for the rate
    rate = math.radians(10.0) / 20.0
    mariner.check_params("zigzag", {"T_delta": 25.0, "delta_dot_max": rate * 1.001})
    with pytest.raises(ParameterError, match="delta_dot_max, T_delta"):
        mariner.check_params("zigzag", {"T_delta": 25.0, "delta_dot_max": rate * 0.999})


def test_zigzag_defaults_and_heading_rule():
    own, _ = mariner.check_params("zigzag")
    assert own == {"rudder_deg": 10.0, "heading_deg": 10.0, "h": 0.1}
    with pytest.raises(ParameterError, match="parameter 'heading_deg': must be > 0"):
        mariner.check_params("zigzag", {"heading_deg": 0.0})


@pytest.mark.parametrize("name, value, rule", [
    ("seed", 1.5, "must be an integer >= 0"),
    ("seed", -1.0, "must be"),
    ("reversals", 1.0, "must satisfy 2 <= \\|reversals\\| <= 20"),
    ("reversals", 2.5, "must be an integer >= 2"),
    ("sides", 3.0, "must be 1 \\(starboard first\\) or 2"),
    ("sides", 1.5, "must be an integer >= 1"),
])
def test_identify_integer_rules(name, value, rule):
    with pytest.raises(ParameterError, match=f"parameter '{name}': {rule}"):
        mariner.check_params("identify", {name: value})


def test_identify_accepts_the_edges_of_its_integer_rules():
    own, _ = mariner.check_params("identify", {"seed": 0.0, "reversals": 2.0, "sides": 2.0})
    assert (own["seed"], own["reversals"], own["sides"]) == (0.0, 2.0, 2.0)
    own, _ = mariner.check_params("identify", {"sides": 1.0, "reversals": 20.0})
    assert own["sides"] == 1.0 and own["rudder_deg"] == 10.0 and own["sample"] == 1.0


def test_unknown_and_excluded_names_are_refused_by_name():
    with pytest.raises(ParameterError, match="parameter 'Uo': unknown parameter \\(known: "
                                             "rudder_deg, h, "):
        mariner.check_params("turning-circle", {"Uo": 5.0})
    with pytest.raises(ParameterError, match="parameter 'V_c': not available here \\(V_c, "
                                             "beta_c: the manoeuvres are run in calm water\\)"):
        mariner.check_params("zigzag", {"V_c": 1.0})
    with pytest.raises(ParameterError, match="parameter 'beta_c': not available here.*Nomoto "
                                             "derivation"):
        mariner.check_params("nomoto", {"beta_c": 1.0})
    own, mp = mariner.check_params("mission", {"V_c": 0.5, "beta_c_deg": 30.0})
    assert own["V_c"] == 0.5 and own["beta_c_deg"] == 30.0 and own["Delta"] is None
    with pytest.raises(ParameterError, match="parameter 'U0': must be > 0"):
        mariner.check_params("nomoto", {"U0": -7.0})
    with pytest.raises(ParameterError, match="parameter 'U0': must satisfy 0.5 <= \\|U0\\| <= 15"):
        mariner.check_params("nomoto", {"U0": 20.0})
    with pytest.raises(ValueError, match="unknown kind 'spiral'"):
        mariner.check_params("spiral")
    with pytest.raises(ParameterError, match="parameter 'vessel': must be one of: mariner"):
        mariner.vessel("titanic")


def test_imo_limits_are_continuous_at_10_and_30_seconds():
    # 5 + L/(2U) = 10 and 17.5 + 0.75 L/U = 25 at L/U = 10; 20 and 40 at L/U = 30
    assert mariner.imo_zigzag_limits(100.0, 10.0) == pytest.approx((10.0, 25.0))
    assert mariner.imo_zigzag_limits(99.0, 10.0) == (10.0, 25.0)
    assert mariner.imo_zigzag_limits(300.0, 10.0) == pytest.approx((20.0, 40.0))
    assert mariner.imo_zigzag_limits(290.0, 10.0) == pytest.approx((19.5, 39.25))
    assert mariner.imo_zigzag_limits(101.0, 10.0) == pytest.approx((10.05, 25.075))


def test_the_ship_length_range_starts_at_20_m():
    own, mp = mariner.check_params("nomoto", {"L": 20.0})
    assert mp == {"L": 20.0}
    with pytest.raises(ParameterError, match="parameter 'L': must satisfy 20 <= \\|L\\| <= 400 m"):
        mariner.check_params("nomoto", {"L": 19.9})
    assert mariner.check_params("nomoto", {"L": 400.0})[1] == {"L": 400.0}


def test_simulate_waypoints_takes_one_step_and_refuses_zero_before_any_run(tmp_path):
    from gnc_sym.errors import OutputExistsError

    out = tmp_path / "kept.csv"
    out.write_text("keep")
    # steps = 1 passes the steps rule, so the existing file is what is refused (nothing runs)
    with pytest.raises(OutputExistsError):
        mariner.simulate_waypoints(steps=1, out=out)
    for bad in (0, 1.5, True):
        with pytest.raises(ParameterError, match="parameter 'steps': must be an integer >= 1"):
            mariner.simulate_waypoints(steps=bad, out=out)
    assert out.read_text() == "keep"


def test_leg_overshoot_counts_only_after_the_first_crossing_of_the_line():
    """A leg due North from (0, 0): y_e = E. The approach from E = -5 m is excluded; after the
    first crossing the largest |y_e| is 3 m; the second leg (due East, y_e = -(N - 100)) never
    crosses, so it adds nothing."""
    import numpy as np

    wps = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0]])
    N = np.array([0.0, 10.0, 20.0, 30.0, 99.0, 98.0])
    E = np.array([-5.0, 2.0, -1.0, 3.0, 10.0, 20.0])
    k = np.array([1.0, 1.0, 1.0, 1.0, 2.0, 2.0])
    y_e, worst = mariner._leg_errors(wps, N, E, k)
    np.testing.assert_allclose(y_e, [-5.0, 2.0, -1.0, 3.0, 1.0, 2.0], atol=1e-12)
    assert worst == pytest.approx(3.0)
