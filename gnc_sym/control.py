"""Vehicle-independent feedback laws: actuator saturation and the PD heading law.

Each function accepts numbers (returns floats or arrays) or CasADi symbols (returns CasADi
expressions), so one law is derived symbolically, linearised by exact Jacobians, evaluated in a
Python loop and compiled into generated C. The gains are designed elsewhere, for the vehicle at
hand (e.g. :func:`gnc_sym.models.ship.nomoto_pd_gains` for a Nomoto ship).

- :func:`saturate`: sat(u) = max(−u_max, min(u, u_max));
- :func:`pd_heading`: δ = sat(−K_p ssa(ψ − ψ_d) − K_d r), the PD heading autopilot
  ([F21] §15.3; exam 1f, 1h; its K_i = 0 special case of the PID law of §15.3 in 4c).

Angles in rad, rates in rad/s; the heading error is wrapped with :func:`gnc_sym.kinematics.ssa`
to [−π, π), so a heading just across the ±π cut gives a small error, not one of almost 2π. The
wrap has zero derivative almost everywhere, so the law's Jacobian is that of the unwrapped PD.

Reference
---------
[F21] T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley
2021, Ch. 15 (PID autopilots, actuator saturation).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .kinematics import ssa

__all__ = ["saturate", "pd_heading"]

_CA = (ca.SX, ca.MX, ca.DM)


def saturate(u, u_max):
    """Symmetric saturation sat(u) = max(−u_max, min(u, u_max)).

    For CasADi values written as nested ``if_else`` selections, which CasADi generates as inline C
    ternaries (``c ? a : 0``), where ``fmin``/``fmax`` are calls into the generated library's
    wrappers and on into libm. The values equal ``numpy.clip`` for every finite u, and a NaN u
    stays NaN (as with ``numpy.clip``) instead of being clipped to a limit.

    Parameters
    ----------
    u : float, numpy array or casadi SX/MX/DM
    u_max : float or casadi symbol, > 0

    Returns
    -------
    float, ndarray or casadi expression

    Examples
    --------
    >>> saturate(2.0, 0.5), saturate(-0.2, 0.5)
    (0.5, -0.2)
    """
    if isinstance(u, _CA) or isinstance(u_max, _CA):
        return ca.if_else(u > u_max, u_max, ca.if_else(u < -u_max, -u_max, u))
    out = np.clip(np.asarray(u, dtype=float), -float(u_max), float(u_max))
    return float(out) if out.ndim == 0 else out


def pd_heading(psi, psi_d, r, Kp, Kd, delta_max=None):
    """PD heading law δ = −K_p ssa(ψ − ψ_d) − K_d r, saturated at ±δ_max when given.

    Parameters
    ----------
    psi, psi_d : float, array or casadi symbol
        Heading and desired heading (rad).
    r : float, array or casadi symbol
        Yaw rate (rad/s), the derivative term (no derivative of ψ_d: a constant or slowly
        varying command).
    Kp, Kd : float or casadi symbol
        Proportional (rad/rad) and derivative (s) gains.
    delta_max : float or casadi symbol, optional
        Actuator limit (rad); None for the unsaturated (linear) law.

    Returns
    -------
    delta : actuator command (rad)

    Examples
    --------
    >>> round(pd_heading(-3.13, 3.13, 0.0, 1.0, 0.0), 6)   # across the ±π cut: a small error
    -0.023185
    """
    delta = -Kp * ssa(psi - psi_d) - Kd * r
    return delta if delta_max is None else saturate(delta, delta_max)
