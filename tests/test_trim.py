"""gnc_sym.trim with prescribed derivatives (``targets``), against hand-worked steady turns.

A steady turn is a trim whose heading moves at a chosen rate: the residual of ψ is ψ̇ − ψ̇* = 0,
not ψ̇ = 0. The closed forms are worked by hand here:

- first-order Nomoto ship, T ṙ + r = K δ, ψ̇ = r: the steady turn r* = ψ̇* needs δ* = ψ̇*/K
  (Fossen 2021, §7.2; r = K δ in the steady state), with the sign of ψ̇*;
- the cross-track kinematics ẏ_e = U sin(ψ − χ_p): a steady drift ẏ_e* = c off a path at χ_p
  needs ψ* = χ_p + asin(c/U), with r* = δ* = 0.
"""
import math

import pytest

from gnc_sym.errors import DesignError, ParameterError
from gnc_sym.models import ship
from gnc_sym.trim import trim


@pytest.mark.parametrize("psi_dot", [0.01, -0.02, 0.004])
def test_nomoto_steady_turn_rudder_is_rate_over_gain(psi_dot):
    m = ship.nomoto_yaw()
    K, T = 0.07, 40.0
    tp = trim(m, free=["r", "delta"], residuals=["psi", "r"], targets={"psi": psi_dot},
              p={"K": K, "T": T}, fixed={"psi": 0.3})
    d = tp.as_dict()
    assert d["x"]["r"] == pytest.approx(psi_dot, rel=1e-12)
    assert d["u"]["delta"] == pytest.approx(psi_dot / K, rel=1e-12)
    assert math.copysign(1.0, d["u"]["delta"]) == math.copysign(1.0, psi_dot)   # the sign
    assert d["x"]["psi"] == 0.3                                                  # held
    assert d["xdot"]["psi"] == pytest.approx(psi_dot, rel=1e-12)
    assert d["xdot"]["r"] == pytest.approx(0.0, abs=1e-12)
    assert tp.residual < 1e-10


def test_path_following_steady_turn_by_speed_and_radius():
    """At U = 5 m/s on a circle of radius 250 m to port: ψ̇* = −U/R = −0.02 rad/s, δ* = ψ̇*/K
    for the default K of the model (0.1 1/s)."""
    m = ship.path_following()
    U, R = 5.0, 250.0
    tp = trim(m, free=["r", "delta"], residuals=["psi", "r"], targets={"psi": -U / R},
              p={"U": U})
    assert tp.as_dict()["x"]["r"] == pytest.approx(-0.02, rel=1e-12)
    assert tp.as_dict()["u"]["delta"] == pytest.approx(-0.02 / 0.1, rel=1e-12)


@pytest.mark.parametrize("c", [2.0, -1.5])
def test_cross_track_steady_drift_heading_is_asin(c):
    m = ship.cross_track()
    U, chi_p = 10.0, 0.4
    tp = trim(m, free=["psi", "r", "delta"], residuals=["y_e", "psi", "r"], targets={"y_e": c},
              p={"U": U, "chi_p": chi_p})
    d = tp.as_dict()
    assert d["x"]["psi"] == pytest.approx(chi_p + math.asin(c / U), rel=1e-12)
    assert d["x"]["r"] == pytest.approx(0.0, abs=1e-14)
    assert d["u"]["delta"] == pytest.approx(0.0, abs=1e-14)
    assert d["xdot"]["y_e"] == pytest.approx(c, rel=1e-12)


def test_unreachable_target_is_refused_naming_it():
    """ẏ_e = 12 m/s at U = 10 m/s has no solution (|sin| <= 1): a DesignError naming the target."""
    m = ship.cross_track()
    with pytest.raises(DesignError, match=r"dy_e/dt = 12, dpsi/dt = 0, dr/dt = 0 for psi"):
        trim(m, free=["psi", "r", "delta"], residuals=["y_e", "psi", "r"], targets={"y_e": 12.0},
             p={"U": 10.0})
    with pytest.raises(ParameterError, match="residuals"):
        trim(m, free=["psi", "r", "delta"], residuals=["y_e", "psi", "r"], targets={"x": 1.0})


def _two_roots():
    """y' = y (y - 1.5): trims at y = 0 and y = 1.5; Newton from 0 stays at 0, from 1 goes to 1.5
    (1 - (1 - 1.5)/(2 - 1.5) = 2, then on to 1.5)."""
    from gnc_sym.model import Model

    m = Model("two_roots")
    y = m.state("y")
    m.set_dynamics(y=y * (y - 1.5))
    m.output("twice", 2 * y)
    return m


def test_default_start_is_zero_and_a_guess_selects_the_other_trim():
    m = _two_roots()
    assert trim(m, free=["y"]).x[0] == 0.0
    assert trim(m, free=["y"], guess={"y": 1.0}).x[0] == pytest.approx(1.5, rel=1e-14)
    # an output equation instead of the derivative: 2 y = 1 -> y = 0.5 (dy/dt left free)
    tp = trim(m, free=["y"], residuals=[], outputs={"twice": 1.0})
    assert tp.x[0] == pytest.approx(0.5, rel=1e-14)
    assert tp.xdot[0] == pytest.approx(0.5 * (0.5 - 1.5), rel=1e-14)


def test_a_start_that_does_not_converge_is_refused_and_the_next_one_is_tried():
    """Cross-track drift of 2 m/s at U = 10 m/s (psi* = asin(0.2)): two Newton iterations from
    psi = 1.2 leave a residual of about 1e-4 (refused: not below tol = 1e-10); from psi = 0.2
    they converge, so the same call with that second start succeeds."""
    m = ship.cross_track()
    kw = dict(free=["psi", "r", "delta"], residuals=["y_e", "psi", "r"], targets={"y_e": 2.0},
              p={"U": 10.0}, max_iter=2)
    with pytest.raises(DesignError, match="best residual"):
        trim(m, guess={"psi": 1.2}, **kw)
    tp = trim(m, guess={"psi": 1.2}, guesses=[{"psi": 0.2}], **kw)
    assert tp.as_dict()["x"]["psi"] == pytest.approx(math.asin(0.2), rel=1e-12)
    assert tp.residual < 1e-10


def test_names_are_checked_before_any_computation():
    m = _two_roots()
    with pytest.raises(ParameterError, match=r"'outputs'.*'twyce'.*known: twice"):
        trim(m, free=["y"], residuals=[], outputs={"twyce": 1.0})
    with pytest.raises(ParameterError, match=r"'free'.*distinct"):
        trim(ship.nomoto_yaw(), free=["r", "r"], residuals=["psi", "r"])
    with pytest.raises(ParameterError, match=r"'free'.*1 free \(r\) for 2 equations"):
        trim(ship.nomoto_yaw(), free=["r"], residuals=["psi", "r"])
    with pytest.raises(ParameterError, match=r"'free'.*2 free \(r, delta\) for 1 equations"):
        trim(ship.nomoto_yaw(), free=["r", "delta"], residuals=["r"])
    with pytest.raises(ParameterError, match=r"'free'.*'q'"):
        trim(m, free=["q"])
    with pytest.raises(ParameterError, match=r"'x'"):
        trim(m, free=["y"], fixed={"x": 1.0})


def test_a_start_where_the_equations_are_not_finite_is_no_trim():
    """y' = sqrt(y) - 1 from y = -1: the residual is NaN there (it was accepted as a trim, NaN
    not being >= tol); the next start (0.5) converges to y = 1."""
    import casadi as ca
    from gnc_sym.model import Model

    m = Model("root_of_sqrt")
    y = m.state("y")
    m.set_dynamics(y=ca.sqrt(y) - 1)
    with pytest.raises(DesignError, match="no trim"):
        trim(m, free=["y"], guess={"y": -1.0})
    assert trim(m, free=["y"], guess={"y": -1.0}, guesses=[{"y": 0.5}]).x[0] == pytest.approx(1.0)


def test_the_first_converged_start_is_returned_and_the_best_failure_is_reported():
    """With tol = 1e-9, three Newton iterations from psi = 1.2 reach a residual of about 2e-10:
    accepted, so the second start (which would reach 1e-16) is not tried. With one iteration,
    neither start converges and the refusal reports the smaller residual (psi = 0.2's, about
    2e-6, not psi = 1.2's 0.11). No equations and no unknowns: residual exactly 0."""
    m = ship.cross_track()
    kw = dict(free=["psi", "r", "delta"], residuals=["y_e", "psi", "r"], targets={"y_e": 2.0},
              p={"U": 10.0})
    tp = trim(m, max_iter=3, tol=1e-9, guess={"psi": 1.2}, guesses=[{"psi": 0.2}], **kw)
    assert 1e-12 < tp.residual < 1e-9
    with pytest.raises(DesignError) as e:
        trim(m, max_iter=1, guess={"psi": 0.2}, guesses=[{"psi": 1.2}], **kw)
    best = float(str(e.value).split("best residual ")[1].rstrip(")"))
    assert best < 1e-4
    assert trim(_two_roots(), free=[], residuals=[]).residual == 0.0


def test_a_start_where_newton_diverges_is_skipped_for_the_next():
    """y' = y^2 - 2 from y = 0: the Jacobian is zero, Newton's step is infinite (no finite
    point); the next start, y = 1, converges to sqrt(2)."""
    from gnc_sym.model import Model

    m = Model("sqrt_two")
    y = m.state("y")
    m.set_dynamics(y=y**2 - 2)
    tp = trim(m, free=["y"], guess={"y": 0.0}, guesses=[{"y": 1.0}])
    assert tp.x[0] == pytest.approx(math.sqrt(2.0), rel=1e-14)
