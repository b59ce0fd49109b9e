"""Mutation-score tests of gnc_sym/fixedwing.py (issue 24).

Independent sources: the inertia constants of [BM12] §3.3 worked in exact rational arithmetic
(fractions) for a made-up inertia whose every difference is distinct, so no Γ_i can be confused
with another, and the Aerosonde values of Table E.2 (shared/reference/aerosonde.md) typed here.
"""
from fractions import Fraction as F

import casadi as ca
import pytest

from gnc_sym import fixedwing as fw


def test_inertia_constants_exact_rationals():
    Jx, Jy, Jz, Jxz = F(2), F(3), F(7), F(1, 2)
    G = Jx * Jz - Jxz ** 2                                    # 14 - 1/4 = 55/4
    want = {"Gamma": F(55, 4),
            "Gamma1": F(1, 2) * (2 - 3 + 7) / G,              # 3 / (55/4) = 12/55
            "Gamma2": (7 * (7 - 3) + F(1, 4)) / G,            # (113/4)/(55/4) = 113/55
            "Gamma3": 7 / G, "Gamma4": F(1, 2) / G,           # 28/55, 2/55
            "Gamma5": F(7 - 2, 3), "Gamma6": F(1, 6),
            "Gamma7": ((2 - 3) * 2 + F(1, 4)) / G,            # (-7/4)/(55/4) = -7/55
            "Gamma8": 2 / G}                                  # 8/55
    assert want["Gamma1"] == F(12, 55) and want["Gamma7"] == F(-7, 55)
    got = fw.inertia_constants(Jx, Jy, Jz, Jxz)
    assert got == want


def test_inertia_constants_aerosonde_and_casadi():
    Jx, Jy, Jz, Jxz = 0.8244, 1.135, 1.759, 0.1204
    G = 0.8244 * 1.759 - 0.1204 ** 2
    num = fw.inertia_constants(Jx, Jy, Jz, Jxz)
    assert num["Gamma"] == pytest.approx(G, rel=1e-15)
    assert num["Gamma3"] == pytest.approx(1.759 / G) and num["Gamma8"] == pytest.approx(0.8244 / G)
    s = [ca.SX.sym(n) for n in ("Jx", "Jy", "Jz", "Jxz")]
    out = fw.inertia_constants(*s)
    f = ca.Function("f", s, list(out.values()))
    for k, v in zip(out, f(Jx, Jy, Jz, Jxz)):
        assert float(v) == pytest.approx(num[k], rel=1e-14), k
