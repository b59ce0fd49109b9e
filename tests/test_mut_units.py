"""gnc_sym.units called directly: the rule's edges, the conversion factors against pint and by
hand, the converter Model, the offset units and the FMI base units (issue 24 mutation tests)."""
import math

import pint
import pytest

from gnc_sym import units
from gnc_sym.errors import ModelError

UREG = pint.UnitRegistry()


def test_normalise():
    assert units.normalise(None) == "" and units.normalise("  m/s ") == "m/s"
    assert units.normalise(3) == "3"


@pytest.mark.parametrize("a, b, c", [
    ("deg", "rad", math.pi / 180), ("rad", "deg", 180 / math.pi), ("kn", "m/s", 1852 / 3600),
    ("km/h", "m/s", 1 / 3.6), ("ft", "m", 0.3048), ("rad/s", "1/s", 1.0), ("N m", "J", 1.0),
    ("-", "1", 1.0), ("1", "rad", 1.0), ("", "", 1.0), ("m", "m", 1.0),
    ("kg m^2", "g cm^2", 1e7), ("deg/s", "rad/s", math.pi / 180),
])
def test_factor_by_hand_and_against_pint(a, b, c):
    assert units.factor(a, b) == pytest.approx(c, rel=1e-14)
    qa = UREG.Quantity(1.0, a if a not in ("", "-", "1") else "dimensionless")
    qb = "dimensionless" if b in ("", "-", "1") else b
    assert units.factor(a, b) == pytest.approx(qa.to(qb).magnitude, rel=1e-14)
    assert isinstance(units.factor(a, b), float)


def test_factor_refusals_name_both_units():
    with pytest.raises(ModelError, match="'m' and 's' have different dimensions"):
        units.factor("m", "s")
    with pytest.raises(ModelError, match="'rad' and 'm' have different dimensions"):
        units.factor("rad", "m")
    with pytest.raises(ModelError, match="'furlongz' is not a unit pint understands"):
        units.factor("m", "furlongz")
    with pytest.raises(ModelError, match="is not a unit"):
        units.factor("m/", "m")


@pytest.mark.parametrize("a, b", [("degC", "K"), ("K", "degC"), ("degC", "degF")])
def test_offset_units_are_refused(a, b):
    # 1 °C = 274.15 K but 2 °C = 275.15 K: no factor (the bug: 274.15 was returned)
    assert UREG.Quantity(2.0, a).to(b).magnitude != 2 * UREG.Quantity(1.0, a).to(b).magnitude
    with pytest.raises(ModelError, match="offset"):
        units.factor(a, b)
    assert not units.compatible(a, b)
    with pytest.raises(ModelError, match="offset"):
        units.fmi_base_units(a if a != "K" else b)


def test_temperature_differences_have_a_factor():
    assert units.factor("delta_degC", "K") == 1.0
    assert units.factor("degC/s", "K/s") == pytest.approx(1.0)
    assert units.factor("delta_degF", "K") == pytest.approx(5 / 9, rel=1e-14)
    assert units.fmi_base_units("K") == {"K": 1}


@pytest.mark.parametrize("a, b, ok", [
    ("", "furlongz", True), ("furlongz", "", True), ("furlongz", "furlongz", True),
    ("rad", "1", True), ("-", "rad", True), ("m", "km", False), ("J", "N m", True),
    ("rad/s", "deg/s", False), ("m", "s", False), ("furlongz", "m", False),
    (None, "m", True), (" m ", "m", True),
])
def test_compatible_rule(a, b, ok):
    assert units.compatible(a, b) is ok


def test_compatible_tolerance_is_relative_1e_12():
    # a unit defined 1 + 1e-13 times another is "the same number"; 1 + 1e-9 is not
    r = units._registry()
    r.define("mtest13 = 1.0000000000001 * m")
    r.define("mtest9 = 1.000000001 * m")
    assert units.compatible("mtest13", "m") and not units.compatible("mtest9", "m")


def test_converter_model():
    c = units.converter("psi_d_deg", "deg", "psi_d", "rad")
    assert c.name == "psi_d_deg_to_psi_d" and c.input_names == ["psi_d_deg"]
    assert c.output_names == ["psi_d"]
    assert c.inputs[0].unit == "deg" and c.output_units["psi_d"] == "rad"
    y = c.h([], [90.0], [])
    assert float(y) == pytest.approx(math.pi / 2, rel=1e-15)
    assert "1.7453292519943295e-02" in c.description or "0.017453292519943295" in c.description
    k = units.converter("v", " kn ", "v_ms", "m/s", name="knots")
    assert k.name == "knots" and k.inputs[0].unit == "kn"
    assert float(k.h([], [10.0], [])) == pytest.approx(18520 / 3600, rel=1e-15)
    with pytest.raises(ModelError, match="offset"):
        units.converter("T", "degC", "T_K", "K")


@pytest.mark.parametrize("unit, base", [
    ("1", {}), ("arcmin", {"rad": 1, "factor": math.pi / 180 / 60}),
    ("arcsec", {"rad": 1, "factor": math.pi / 180 / 3600}),
    ("turn", {"rad": 1, "factor": 2 * math.pi}), ("deg/s^2", {"rad": 1, "s": -2,
                                                           "factor": math.pi / 180}),
    ("rad^2", {"rad": 2}), ("km", {"m": 1, "factor": 1000.0}), ("g", {"kg": 1, "factor": 1e-3}),
    ("A", {"A": 1}), ("mol/s", {"mol": 1, "s": -1}), ("cd", {"cd": 1}),
    ("N m/rad", {"kg": 1, "m": 2, "s": -2, "rad": -1}), ("1/deg", {"rad": -1,
                                                                  "factor": 180 / math.pi}),
    ("m^0.5", {"m": 0.5}), ("  m  ", {"m": 1}),
])
def test_fmi_base_units_more_cases(unit, base):
    got = units.fmi_base_units(unit)
    assert set(got) == set(base)
    for k, v in base.items():
        assert got[k] == pytest.approx(v, rel=1e-14)
        if k != "factor" and float(v).is_integer():
            assert isinstance(got[k], int)


def test_fmi_base_units_refusals():
    with pytest.raises(ModelError, match="is not a unit"):
        units.fmi_base_units("furlongz")
    # a dimension FMI has no base unit for (defined here in the module's registry)
    units._registry().define("gncwidget = [gnc_test_dimension]")
    with pytest.raises(ModelError, match="no FMI base unit"):
        units.fmi_base_units("gncwidget")
    assert units.fmi_base_units("byte") == {"factor": 8.0}      # dimensionless, but 8 bits


def test_an_offset_below_the_base_zero_is_refused_too():
    """A unit whose zero lies below the base unit's (defined here: 0 degneg = -10 K) differs by
    an offset as much as degC does (its zero 273.15 K above): no factor either way."""
    units._registry().define("degneg = kelvin; offset: -10")
    with pytest.raises(ModelError, match="offset"):
        units.factor("degneg", "K")
    with pytest.raises(ModelError, match="offset"):
        units.factor("K", "degneg")
