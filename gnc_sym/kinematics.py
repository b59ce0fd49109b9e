"""Euler-angle kinematics (Fossen 2021, Ch. 2; MSS / PythonVehicleSimulator ``gnc.py``).

All functions accept CasADi symbols (SX/MX) or numbers. Numeric inputs give numpy arrays; symbolic
inputs give CasADi matrices, so the same code builds models and evaluates them.

Conventions: Θ = [φ, θ, ψ] (roll, pitch, yaw, rad), zyx order; η = [N, E, D, φ, θ, ψ],
ν = [u, v, w, p, q, r] (body frame, m/s and rad/s).
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .errors import GncError

_SYM = (ca.SX, ca.MX)


def _is_sym(*args):
    return any(isinstance(a, _SYM) for a in args)


def _lib(*args):
    return ca if _is_sym(*args) else np


def _mat(rows, *args):
    if _is_sym(*args):
        return ca.vertcat(*[ca.horzcat(*r) for r in rows])
    return np.array(rows, dtype=float)


def Rzyx(phi, theta, psi):
    """Rotation matrix R_b^n(Θ) = R_z(ψ) R_y(θ) R_x(φ) from BODY to NED (Fossen 2021, eq. 2.18).

    Parameters
    ----------
    phi, theta, psi : float or casadi symbol
        Roll, pitch and yaw angles (rad).

    Returns
    -------
    3x3 array (numpy) or casadi matrix; orthonormal with determinant 1.
    """
    L = _lib(phi, theta, psi)
    cphi, sphi = L.cos(phi), L.sin(phi)
    cth, sth = L.cos(theta), L.sin(theta)
    cpsi, spsi = L.cos(psi), L.sin(psi)
    return _mat([
        [cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth],
        [spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi],
        [-sth, cth * sphi, cth * cphi],
    ], phi, theta, psi)


def Tzyx(phi, theta):
    """Euler-angle rate matrix T_Θ(Θ) with Θ̇ = T_Θ ω_b/n^b (Fossen 2021, eq. 2.29).

    T = [[1, sφ tθ, cφ tθ], [0, cφ, −sφ], [0, sφ/cθ, cφ/cθ]]; singular at θ = ±90°.
    ``phi``, ``theta`` in rad; T maps body rates (rad/s) to Euler-angle rates (rad/s).

    Raises
    ------
    GncError
        For a numeric θ within 1e-9 of ±π/2 (the Euler-angle singularity), instead of inf/NaN.
    """
    if not _is_sym(phi, theta) and abs(math.cos(float(theta))) < 1e-9:
        raise GncError(f"Tzyx: theta = {float(theta):.6g} rad is the Euler-angle singularity "
                       "(theta = ±90 deg); use quaternions there")
    L = _lib(phi, theta)
    cphi, sphi = L.cos(phi), L.sin(phi)
    cth, sth = L.cos(theta), L.sin(theta)
    return _mat([
        [1, sphi * sth / cth, cphi * sth / cth],
        [0, cphi, -sphi],
        [0, sphi / cth, cphi / cth],
    ], phi, theta)


def Smtrx(a):
    """Skew-symmetric matrix S(a) with S(a) b = a × b (Fossen 2021, eq. 2.10); ``a`` a 3-vector
    (any unit; S(a) has the unit of a)."""
    if _is_sym(a):
        a = ca.vec(a) if not isinstance(a, (list, tuple)) else ca.vertcat(*a)
        return ca.vertcat(ca.horzcat(0, -a[2], a[1]), ca.horzcat(a[2], 0, -a[0]),
                          ca.horzcat(-a[1], a[0], 0))
    if isinstance(a, (list, tuple)) and any(_is_sym(e) for e in a):
        return Smtrx(ca.vertcat(*a))
    a = np.asarray(a, dtype=float).ravel()
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def Hmtrx(r):
    """System transformation matrix H(r) = [[I₃, Sᵀ(r)], [0, I₃]] (Fossen 2021, Ch. 3; MSS ``Hmtrx.m``).

    ν_P = H(r) ν_O is the generalised velocity at the point P with r = r_OP (from O to P), and
    H(r)⁻¹ = H(−r). Accepts numbers (numpy 6x6) or CasADi symbols.
    """
    S = Smtrx(r)
    if isinstance(S, (ca.SX, ca.MX)):
        I3 = ca.DM.eye(3)
        return ca.vertcat(ca.horzcat(I3, S.T), ca.horzcat(ca.DM.zeros(3, 3), I3))
    H = np.eye(6)
    H[:3, 3:] = S.T
    return H


def J(eta):
    """6-DOF kinematic transformation η̇ = J_Θ(η) ν, J = diag(R_b^n(Θ), T_Θ(Θ)) (Fossen 2021, eq. 2.40).

    ``eta`` = [N, E, D, φ, θ, ψ] (m, rad); returns a 6x6 matrix mapping ν = [u, v, w, p, q, r]
    (m/s, rad/s) to η̇ (m/s, rad/s).
    """
    phi, theta, psi = eta[3], eta[4], eta[5]
    R, T = Rzyx(phi, theta, psi), Tzyx(phi, theta)
    if _is_sym(phi, theta, psi):
        Z = ca.SX.zeros(3, 3) if not isinstance(R, ca.MX) else ca.MX.zeros(3, 3)
        return ca.vertcat(ca.horzcat(R, Z), ca.horzcat(Z, T))
    out = np.zeros((6, 6))
    out[:3, :3], out[3:, 3:] = R, T
    return out


def ssa(angle):
    """Smallest signed angle: maps an angle (rad) to [−π, π) (Fossen 2021, eq. 2.236; MSS ``ssa``).

    ssa(x) = mod(x + π, 2π) − π, written with floor so it works for CasADi symbols too.
    """
    if _is_sym(angle):
        return angle - 2 * ca.pi * ca.floor((angle + ca.pi) / (2 * ca.pi))
    a = np.asarray(angle, dtype=float)
    out = np.mod(a + np.pi, 2 * np.pi) - np.pi
    return float(out) if out.ndim == 0 else out
