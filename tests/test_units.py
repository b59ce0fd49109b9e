"""Units at the connections of interconnect (pint's unit algebra), the explicit converter, the
FMI base units, and the near-name check of unconnected inputs."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gnc_sym import units
from gnc_sym.errors import ModelError
from gnc_sym.model import Model, interconnect


def source(unit, name="delta"):
    m = Model("ctrl")
    e = m.input("e", unit="rad")
    m.output(name, -2.0 * e, unit=unit)
    return m


def plant(unit="rad", name="delta"):
    m = Model("rudder")
    x = m.state("x", unit="rad")
    d = m.input(name, unit=unit)
    m.set_dynamics(x=d - x)
    return m


def test_deg_output_into_rad_input_is_refused_naming_signal_and_units():
    with pytest.raises(ModelError) as e:
        interconnect([source("deg"), plant("rad")], name="l")
    msg = str(e.value)
    assert "signal 'delta' is in 'deg' as the output of 'ctrl' and in 'rad' as the input of " \
           "'rudder'" in msg and "units.converter(" in msg and "\n" not in msg


@pytest.mark.parametrize("a,b", [("rad", "rad"), ("", "deg"), ("rad", ""), ("rad/s", "1/s"),
                                 ("N m", "J"), ("kg m^2", "kg*m**2"), ("-", "1")])
def test_compatible_units_connect(a, b):
    loop = interconnect([source(a), plant(b)], name="l")
    assert loop.input_names == ["e"]


@pytest.mark.parametrize("a,b", [("deg", "rad"), ("m", "s"), ("m/s", "kn"), ("rad/s", "deg/s")])
def test_incompatible_units_are_refused(a, b):
    assert not units.compatible(a, b)
    with pytest.raises(ModelError, match=f"in '{a}' as the output"):
        interconnect([source(a), plant(b)], name="l")


def test_two_inputs_sharing_one_external_signal_must_agree():
    a, b = plant("rad"), Model("other")
    y = b.state("y")
    d = b.input("delta", unit="deg")
    b.set_dynamics(y=d)
    with pytest.raises(ModelError, match="'delta' is in 'rad' as the input of 'rudder'"):
        interconnect([a, b], name="l")


def test_converter_is_explicit_and_exact():
    assert units.factor("deg", "rad") == math.pi / 180          # pint: 1 deg = π/180 rad
    assert units.factor("kn", "m/s") == pytest.approx(1852 / 3600, rel=1e-15)
    conv = units.converter("delta_deg", "deg", "delta", "rad")
    loop = interconnect([source("deg", name="delta_deg"), conv, plant("rad")], name="l")
    sys = loop.linearise({"x": 0.0}, {"e": 0.0})
    np.testing.assert_allclose(sys.B, [[-2.0 * math.pi / 180]], rtol=1e-15)   # by hand
    with pytest.raises(ModelError, match="different dimensions"):
        units.factor("m", "s")
    with pytest.raises(ModelError, match="'furlongz' is not a unit"):
        units.factor("furlongz", "m")


@pytest.mark.parametrize("unit,base", [
    ("rad", {"rad": 1}), ("deg", {"rad": 1, "factor": math.pi / 180}),
    ("m/s", {"m": 1, "s": -1}), ("N m/rad", {"kg": 1, "m": 2, "s": -2, "rad": -1}),
    ("kg m^2", {"kg": 1, "m": 2}), ("1/s", {"s": -1}), ("", {}), ("-", {}),
    ("kn", {"m": 1, "s": -1, "factor": 1852 / 3600}),
])
def test_fmi_base_units_by_hand(unit, base):
    got = units.fmi_base_units(unit)
    assert set(got) == set(base)
    for k, v in base.items():
        assert got[k] == pytest.approx(v, rel=1e-14)


def test_unconnected_near_name_input_is_refused_with_the_suggestion():
    with pytest.raises(ModelError) as e:
        interconnect([source("rad"), plant("rad", name="delta_s")], name="l")
    msg = str(e.value)
    assert "input 'delta_s' of 'rudder' is fed by nothing" in msg
    assert "did you mean 'delta'?" in msg and "external=['delta_s']" in msg
    assert "inputs left unconnected: e, delta_s" in msg
    loop = interconnect([source("rad"), plant("rad", name="delta_s")], name="l",
                        external=["delta_s"])
    assert loop.input_names == ["e", "delta_s"]
    loop = interconnect([source("rad"), plant("rad", name="delta_s")], name="l",
                        inputs=["e", "delta_s"])                 # listed: declared external
    assert loop.input_names == ["e", "delta_s"]
    with pytest.raises(ModelError, match="external= 'delta' is not an unconnected input"):
        interconnect([source("rad"), plant("rad", name="delta_s")], name="l",
                     external=["delta"])


def test_a_used_output_does_not_make_a_near_name_suspicious():
    """psi_d (a setpoint) beside a state psi, or an output that feeds something: no refusal."""
    loop = interconnect([source("rad"), plant("rad")], name="l")   # 'e' vs nothing near
    assert loop.input_names == ["e"]


def test_csv_header_carries_units_and_reads_back_by_name(tmp_path):
    from gnc_sym.io import read_csv
    from gnc_sym.simulate import simulate

    m = Model("lag")
    x = m.state("psi", unit="rad")
    y = m.state("q")                                    # no unit: a bare name
    tau = m.param("tau", 2.0, unit="s", domain="positive")
    m.set_dynamics(psi=-x / tau, q=-y)
    res = simulate(m.step(0.5), {"psi": 1.0, "q": 1.0}, 4, backend="vm")
    path = res.to_csv(tmp_path / "lag.csv")
    assert path.read_text().splitlines()[0] == "t [s],psi [rad],q"
    cols, u = read_csv(path)
    assert u == {"t": "s", "psi": "rad", "q": ""}
    np.testing.assert_array_equal(cols["psi"], res["psi"])
    np.testing.assert_array_equal(cols["t"], [0, 0.5, 1.0, 1.5, 2.0])
