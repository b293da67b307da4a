"""Torque-free rigid bodies with analytic oracles: the tennis-racket flip and the axisymmetric top.

One body on a free joint (chart YXZ, :func:`redham.reduction.joints.free`), zero
gravity.  The link frame (the joint's child frame, as in a URDF) is not the
COM frame: the COM sits at ``COM_OFFSET`` in the link frame with principal
axes rotated by ``R_COM = rpy(COM_RPY)`` (URDF convention R_Z R_Y R_X), so an
engine that integrates the link origin (MuJoCo, Drake, DART) has a COM error
that carries its rotation error, and an adapter that gets the inertial frame
wrong is caught.

Notation: ``w`` is the body angular velocity in the principal (COM) frame,
``I = diag(I1, I2, I3)`` the principal inertia, ``R_c`` the world rotation of
the COM frame, ``c`` the COM position, ``L_c = R_c I w`` the angular momentum
about the COM (world), ``L_O = L_c + c x m cdot`` about the world origin.

``free-body``: a 2 kg box of 0.30 x 0.20 x 0.10 m (I = m (b^2 + c^2) / 12 ...
= 8.333e-3, 1.6667e-2, 2.1667e-2 kg m^2), spinning at 12 rad/s about its
intermediate axis (2) with a 0.5 / 0.8 rad/s perturbation about axes 1 / 3 (4.5 deg off).
The intermediate axis is unstable (Dzhanibekov effect): ``w2`` reverses
(the body flips) every ``2 K(k) / s`` seconds (Landau & Lifshitz, Mechanics
§37, with ``L^2 > 2 E I2``):

    w1 = A1 cn(s t + tau0), w2 = A2 sn(s t + tau0), w3 = A3 dn(s t + tau0),
    A1 = sqrt((2E I3 - L^2) / (I1 (I3 - I1))), A2 = sqrt((2E I3 - L^2) / (I2 (I3 - I2))),
    A3 = sqrt((L^2 - 2E I1) / (I3 (I3 - I1))), s = sqrt((I3 - I2)(L^2 - 2E I1) / (I1 I2 I3)),
    k^2 = (I2 - I1)(2E I3 - L^2) / ((I3 - I2)(L^2 - 2E I1)),

at t = 0.766 s (within the 2 s horizon and the 1 s crosscheck horizon; the
next flip is after 2 s).  Its invariants (:func:`invariants`) are the
energy ``E = 1/2 m |cdot|^2 + 1/2 w.I w``, the linear momentum and the angular
momentum about the world origin.

``free-body-axisymmetric``: a 2 kg top with I1 = I2 = 1.25e-2, I3 = 2.0e-2
kg m^2, ``w(0) = (a sin phi, a cos phi, w3)`` with a = 3 rad/s, phi = 0.4,
w3 = 8 rad/s.  Closed form (:func:`axisymmetric_solution`):
``w(t) = (a sin(Om t + phi), a cos(Om t + phi), w3)`` with
``Om = (I1 - I3) w3 / I1`` (Euler's equations), and the orientation

    R_c(t) = exp(t |L_c| / I1 [l]x) R_c(0) exp(t Om [e3]x),      l = L_c / |L_c|,

(space precession at |L_c| / I1 about the fixed L_c, body precession at Om
about the symmetry axis; differentiate: R_c^T R_c' = (|L_c| / I1) R_c^T l + Om e3
= I^-1 R_c^T L_c = w for I1 = I2).

Both bodies translate: COM velocity (0.2, -0.1, 0.05) m/s; the link frame
starts at ``Q0_LINK`` = (x, y, z, theta_Y, theta_X, theta_Z) = (0.1, -0.05, 0.2,
0.2, -0.1, 0.3).
"""
from __future__ import annotations

import numpy as np
from scipy.special import ellipj, ellipk, ellipkinc

from redham.reduction import joints as J, lie
from redham.reduction.model import Body, Joint, MultibodyModel
from redham.reduction.urdf import rpy_to_rotation

from .base import Scenario, register_scenario

COM_OFFSET = np.array([0.04, -0.02, 0.03])        # COM in the link frame (m)
COM_RPY = (0.3, -0.2, 0.5)                        # principal axes in the link frame (URDF rpy)
Q0_LINK = np.array([0.1, -0.05, 0.2, 0.2, -0.1, 0.3])
V_COM = np.array([0.2, -0.1, 0.05])               # COM velocity, world (m/s)

#: The tennis racket: a 2 kg box 0.30 x 0.20 x 0.10 m, spinning about its intermediate axis.
ASYMMETRIC = dict(mass=2.0, inertia=(2.0 * (0.2**2 + 0.1**2) / 12, 2.0 * (0.3**2 + 0.1**2) / 12,
                                     2.0 * (0.3**2 + 0.2**2) / 12),
                  w0=(0.5, 12.0, 0.8))
#: The axisymmetric top: I1 = I2; w(0) = (a sin phi, a cos phi, w3).
AXISYMMETRIC = dict(mass=2.0, inertia=(1.25e-2, 1.25e-2, 2.0e-2), a=3.0, phi=0.4, w3=8.0)


def _params(p: dict) -> dict:
    p = dict(p)
    if "w0" not in p:
        p["w0"] = (p["a"] * np.sin(p["phi"]), p["a"] * np.cos(p["phi"]), p["w3"])
    return p


def free_body_model(mass: float, inertia, name: str) -> MultibodyModel:
    R_off = rpy_to_rotation(COM_RPY)
    body = Body("body", mass, np.diag(inertia), lie.se3(R_off, COM_OFFSET), link_pose=np.eye(4))
    return MultibodyModel([body], [Joint("root_joint", J.free("YXZ"), -1, 0, np.eye(4))], gravity=(0, 0, 0),
                          name=name)


def initial_com_frame(p: dict) -> tuple[np.ndarray, np.ndarray]:
    """World rotation ``R_c(0)`` of the principal frame and COM position ``c(0)``."""
    y, _ = J.free("YXZ").evaluate(Q0_LINK)
    R_off = rpy_to_rotation(COM_RPY)
    return y[:3, :3] @ R_off, y[:3, 3] + y[:3, :3] @ COM_OFFSET


def initial_state(model: MultibodyModel, p: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(q0, v0)``: link frame at ``Q0_LINK``, principal-frame rate ``w0``, COM velocity ``V_COM``.

    The link's body twist is ``(R_L^T cdot - w_L x COM_OFFSET, w_L)`` with
    ``w_L = R_COM w0``; the chart rates solve ``T(q0) thetadot = twist``.
    """
    jt = model.joints[0].type
    y, T = jt.evaluate(Q0_LINK)
    w_L = rpy_to_rotation(COM_RPY) @ np.asarray(p["w0"], float)
    v_L = y[:3, :3].T @ V_COM - np.cross(w_L, COM_OFFSET)
    return Q0_LINK.copy(), np.linalg.solve(T, np.concatenate([v_L, w_L]))


def invariants(p: dict = ASYMMETRIC) -> dict:
    """Analytic invariants of the torque-free body from its initial data.

    ``energy`` (J), ``linear_momentum`` (kg m/s), ``angular_momentum`` about the
    world origin (world frame), and the body-frame Casimirs ``two_E_rot = w.I w``,
    ``L_squared = |I w|^2`` that fix the Euler-equation orbit.
    """
    p = _params(p)
    I, w, m = np.asarray(p["inertia"], float), np.asarray(p["w0"], float), p["mass"]
    Rc, c = initial_com_frame(p)
    P = m * V_COM
    return {"energy": 0.5 * m * V_COM @ V_COM + 0.5 * w @ (I * w), "linear_momentum": P,
            "angular_momentum": Rc @ (I * w) + np.cross(c, P),
            "two_E_rot": float(w @ (I * w)), "L_squared": float((I * w) @ (I * w))}


def elliptic_rates(t, p: dict = ASYMMETRIC) -> np.ndarray:
    """Principal-frame rates ``w(t)`` (len(t), 3) of the asymmetric body by Jacobi's elliptic functions.

    Landau & Lifshitz §37 for I1 < I2 < I3 and ``L^2 > 2E I2``; ``tau0`` from
    ``sn(tau0) = w2(0) / A2``, ``cn(tau0) = w1(0) / A1`` (requires ``w3(0) > 0``).
    """
    I1, I2, I3 = p["inertia"]
    w = np.asarray(p["w0"], float)
    inv = invariants(p)
    E2, L2 = inv["two_E_rot"], inv["L_squared"]
    if not (I1 < I2 < I3 and L2 > E2 * I2 and w[2] > 0):
        raise ValueError("elliptic_rates needs I1 < I2 < I3, L^2 > 2 E I2 and w3(0) > 0")
    A1 = np.sqrt((E2 * I3 - L2) / (I1 * (I3 - I1)))
    A2 = np.sqrt((E2 * I3 - L2) / (I2 * (I3 - I2)))
    A3 = np.sqrt((L2 - E2 * I1) / (I3 * (I3 - I1)))
    s = np.sqrt((I3 - I2) * (L2 - E2 * I1) / (I1 * I2 * I3))
    m = (I2 - I1) * (E2 * I3 - L2) / ((I3 - I2) * (L2 - E2 * I1))
    tau0 = ellipkinc(np.arctan2(w[1] / A2, w[0] / A1), m)
    sn, cn, dn, _ = ellipj(s * np.asarray(t, float) + tau0, m)
    return np.stack([A1 * cn, A2 * sn, A3 * dn], axis=-1)


def flip_times(duration: float, p: dict = ASYMMETRIC) -> np.ndarray:
    """Times in [0, duration] at which ``w2`` changes sign (sn crosses zero at tau = 2 K n)."""
    I1, I2, I3 = p["inertia"]
    inv = invariants(p)
    E2, L2 = inv["two_E_rot"], inv["L_squared"]
    s = np.sqrt((I3 - I2) * (L2 - E2 * I1) / (I1 * I2 * I3))
    m = (I2 - I1) * (E2 * I3 - L2) / ((I3 - I2) * (L2 - E2 * I1))
    w = np.asarray(p["w0"], float)
    A1 = np.sqrt((E2 * I3 - L2) / (I1 * (I3 - I1)))
    A2 = np.sqrt((E2 * I3 - L2) / (I2 * (I3 - I2)))
    tau0 = ellipkinc(np.arctan2(w[1] / A2, w[0] / A1), m)
    K2 = 2 * ellipk(m)
    n = np.arange(np.floor(tau0 / K2) + 1, np.floor((s * duration + tau0) / K2) + 1)
    return (n * K2 - tau0) / s


def axisymmetric_solution(t, p: dict = AXISYMMETRIC) -> dict:
    """Closed form of the axisymmetric top at times ``t``: rates, COM frame, link frame.

    Returns ``w`` (S, 3) principal-frame rates, ``R_com`` (S, 3, 3), ``com``
    (S, 3), ``R_link`` (S, 3, 3) and ``link_origin`` (S, 3).
    """
    p = _params(p)
    I1, I2, I3 = p["inertia"]
    if abs(I1 - I2) > 1e-12 * I1:
        raise ValueError("axisymmetric_solution needs I1 = I2")
    t = np.atleast_1d(np.asarray(t, float))
    Om = (I1 - I3) * p["w3"] / I1
    w = np.stack([p["a"] * np.sin(Om * t + p["phi"]), p["a"] * np.cos(Om * t + p["phi"]),
                  np.full_like(t, p["w3"])], axis=-1)
    Rc0, c0 = initial_com_frame(p)
    Lc = Rc0 @ (np.asarray(p["inertia"]) * np.asarray(p["w0"]))
    rate = np.linalg.norm(Lc) / I1
    ell = Lc / np.linalg.norm(Lc)
    R_com = lie.so3_exp(np.outer(t * rate, ell)) @ Rc0 @ lie.so3_exp(np.outer(t * Om, [0.0, 0.0, 1.0]))
    R_off = rpy_to_rotation(COM_RPY)
    com = c0 + np.outer(t, V_COM)
    R_link = R_com @ R_off.T
    return {"w": w, "R_com": R_com, "com": com, "R_link": R_link,
            "link_origin": com - np.einsum("sij,j->si", R_link, COM_OFFSET)}


def _scenario(name: str, p: dict, description: str) -> Scenario:
    p = _params(p)
    model = free_body_model(p["mass"], p["inertia"], name)
    q0, v0 = initial_state(model, p)
    params = {k: (list(v) if isinstance(v, tuple) else v) for k, v in p.items()}
    params.update(com_offset=COM_OFFSET.tolist(), com_rpy=list(COM_RPY), v_com=V_COM.tolist())
    return Scenario(name, description, model, q0, v0, duration=2.0, params=params)


def free_body() -> Scenario:
    return _scenario("free-body", ASYMMETRIC, "torque-free 0.30 x 0.20 x 0.10 m box spinning at 12 rad/s near its "
                     "intermediate axis (tennis-racket flip at 0.77 s), COM off the link frame")


def free_body_axisymmetric() -> Scenario:
    return _scenario("free-body-axisymmetric", AXISYMMETRIC, "torque-free axisymmetric top (I1 = I2), closed-form "
                     "precession, COM off the link frame")


register_scenario("free-body", free_body)
register_scenario("free-body-axisymmetric", free_body_axisymmetric)
