"""Units of named signals: the compatibility rule of :func:`gnc_sym.model.interconnect`, explicit
conversions, and the FMI 2.0 unit definitions of an FMU.

A unit is the text a model declares (``m.state("psi", unit="rad")``), parsed by pint
(https://pint.readthedocs.io, the maintained unit library of the scientific Python stack):
``"kg m^2"``, ``"N m/rad"``, ``"rad/s"``, ``"1/s"``, ``"deg"``, ``"kn"`` all parse.

The rule
--------
- An **empty** unit (``""``) is *unspecified*: it is accepted with any other unit (a model that
  declares no units is not forced to declare them). ``"-"`` and ``"1"`` are *dimensionless*.
- Two declared units are **compatible** when a value in one is the same number in the other:
  equal dimensions and a conversion factor of exactly 1 (``"rad/s"`` and ``"1/s"``; ``"N m"``
  and ``"J"``; ``"kg m^2"`` and ``"kg*m**2"``). ``"deg"`` and ``"rad"`` are the same dimension
  but a factor π/180 apart, so they are **incompatible**: a ``deg`` output never silently drives
  a ``rad`` input. Convert explicitly with :func:`converter` (a Model ``y = c·u``) or
  :func:`factor`.

pint treats the radian as dimensionless (SI brochure, 9th ed., 2019, §2.3.3: rad = m/m = 1);
so does this rule. The FMU's ``unitDefinitions`` keep it as FMI's base unit ``rad`` (FMI 2.0.4
standard, §2.2.2, ``<BaseUnit rad=...>``).
"""
from __future__ import annotations

import functools
import math

from .errors import ModelError

__all__ = ["normalise", "compatible", "factor", "converter", "fmi_base_units"]

_DIMENSIONLESS = ("", "-", "1")


@functools.lru_cache(maxsize=1)
def _registry():
    import pint

    return pint.UnitRegistry()


def normalise(unit) -> str:
    """The unit text stripped; ``None`` is ``""`` (unspecified)."""
    return "" if unit is None else str(unit).strip()


@functools.lru_cache(maxsize=512)
def _parse(unit):
    ureg = _registry()
    text = "" if unit in ("-", "1") else unit
    try:
        return ureg.Quantity(1.0, ureg.parse_units(text) if text else ureg.dimensionless)
    except Exception:   # pint raises several types (UndefinedUnitError, DefinitionSyntaxError...)
        raise ModelError(f"unit {unit!r} is not a unit pint understands (e.g. 'rad', 'm/s', "
                         "'kg m^2', 'deg')") from None


def factor(from_unit, to_unit) -> float:
    """The number c with value[to_unit] = c · value[from_unit] (e.g. ``factor("deg", "rad")`` =
    π/180), from pint. Refuses units of different dimensions or with an offset (°C, °F: 1 °C
    is 274.15 K but 2 °C is not 2 · 274.15 K).

    Raises
    ------
    ModelError
        An unknown unit, or units of different dimensions (both named).
    """
    a, b = normalise(from_unit), normalise(to_unit)
    if a == b:
        return 1.0
    qa, qb = _parse(a), _parse(b)
    if qa.dimensionality != qb.dimensionality:
        raise ModelError(f"units '{a}' and '{b}' have different dimensions "
                         f"({qa.dimensionality} and {qb.dimensionality}); no conversion")
    try:
        if _has_offset(qa) or _has_offset(qb):
            raise ValueError("offset")
        return float(qa.to(qb.units).magnitude)
    except Exception:
        raise ModelError(f"units '{a}' and '{b}' differ by an offset; convert by hand") from None


def _has_offset(q):
    """True for a unit whose zero is not the base unit's zero (°C, °F): pint converts 1 °C to
    274.15 K, which is no factor (value[K] = value[°C] + 273.15)."""
    return _registry().Quantity(0.0, q.units).to_base_units().magnitude != 0


def compatible(a, b) -> bool:
    """True when a value in unit ``a`` means the same in unit ``b`` (see the module's rule):
    either is empty (unspecified), or the same dimension with a factor of exactly 1."""
    a, b = normalise(a), normalise(b)
    if not a or not b or a == b:
        return True
    try:
        return math.isclose(factor(a, b), 1.0, rel_tol=1e-12)
    except ModelError:
        return False


def converter(name_in, from_unit, name_out, to_unit, name=None):
    """A Model converting a signal explicitly: ``name_out = c · name_in``, c = :func:`factor`.

    Input ``name_in`` in ``from_unit``, output ``name_out`` in ``to_unit``; compose it by name
    between the two parts, e.g. a guidance law in degrees and an autopilot in radians::

        interconnect([guidance, converter("psi_d_deg", "deg", "psi_d", "rad"), autopilot])

    Returns
    -------
    gnc_sym.model.Model
    """
    from .model import Model

    c = factor(from_unit, to_unit)
    m = Model(name or f"{name_in}_to_{name_out}",
              description=f"{name_out} [{to_unit}] = {c:.17g} * {name_in} [{from_unit}]")
    u = m.input(name_in, unit=normalise(from_unit))
    m.output(name_out, c * u, unit=normalise(to_unit))
    return m


_FMI_BASE = {"[mass]": "kg", "[length]": "m", "[time]": "s", "[current]": "A",
             "[temperature]": "K", "[substance]": "mol", "[luminosity]": "cd"}


def fmi_base_units(unit) -> dict:
    """FMI 2.0 ``<BaseUnit>`` attributes of a unit: SI base exponents (``kg, m, s, A, K, mol,
    cd, rad``) and ``factor`` (value in base units = factor · value), e.g. ``"deg"`` ->
    ``{"rad": 1, "factor": π/180}``, ``"N m/rad"`` -> ``{"kg": 1, "m": 2, "s": -2, "rad": -1}``.
    Angles (radian, degree) are kept as the base unit ``rad``, as FMI defines it. A unit with an
    offset (°C, °F) is refused (:class:`ModelError`): it has no factor."""
    ureg = _registry()
    u = normalise(unit)
    if u in _DIMENSIONLESS:
        return {}
    if _has_offset(_parse(u)):   # (and refuse an unknown unit in one line)
        raise ModelError(f"unit {unit!r} has an offset (its zero is not the base unit's); "
                         "no FMI factor")
    out, fac = {}, 1.0
    for name, exp in ureg.parse_units(u)._units.items():
        q = ureg.Quantity(1.0, name)
        if q.dimensionality == ureg.radian.dimensionality and \
                str(name) in ("radian", "degree", "arcminute", "arcsecond", "turn",
                              "revolution"):
            out["rad"] = out.get("rad", 0) + exp
            fac *= q.to("radian").magnitude ** exp
            continue
        base = q.to_base_units()
        fac *= base.magnitude ** exp
        for dim, e in base.dimensionality.items():
            key = _FMI_BASE.get(dim)
            if key is None:
                raise ModelError(f"unit {unit!r}: dimension {dim} has no FMI base unit")
            out[key] = out.get(key, 0) + e * exp
    out = {k: (int(v) if float(v).is_integer() else v) for k, v in out.items() if v != 0}
    if not math.isclose(fac, 1.0, rel_tol=1e-15):
        out["factor"] = fac
    return out
