"""Metric definitions of docs/design.md: scales, conservation drifts, trajectory agreement."""
from __future__ import annotations

import numpy as np

from redham.reduction import lie


def scales(energy0: float, kinetic: np.ndarray, total_mass: float, I_C: np.ndarray) -> dict:
    """S_E = max(|H(0)|, max T_ref); S_P = sqrt(2 m_tot T_max); S_L = S_P rho, rho = sqrt(tr I_C / (2 m_tot))."""
    T_max = float(np.max(kinetic))
    S_E = max(abs(float(energy0)), T_max)
    S_P = float(np.sqrt(2 * total_mass * T_max))
    rho = float(np.sqrt(np.trace(I_C) / (2 * total_mass)))
    return {"energy": S_E, "linear_momentum": S_P, "angular_momentum": S_P * rho}


def drift_series(energy: np.ndarray, momentum: np.ndarray, sc: dict) -> dict[str, np.ndarray]:
    """Per-sample relative errors: |H(t) - H(0)| / S_E, |P(t) - P(0)| / S_P, |L(t) - L(0)| / S_L.

    Only the conserved components count (``sc["conserved"]``: the generators of
    the first-joint symmetry paired with the spatial momentum, e.g. all six for
    a free base, (Px, Py, Lz) for a planar one); with none conserved (a fixed
    base, nonholonomic constraints) the momentum drifts are absent.
    """
    out = {"energy_error_rel": np.abs(energy - energy[0]) / sc["energy"]}
    cons = sc.get("conserved", {"linear": np.eye(6)[:3].tolist(), "angular": np.eye(6)[3:].tolist()})
    for key, scale, name in (("linear", sc["linear_momentum"], "momentum_linear_error_rel"),
                             ("angular", sc["angular_momentum"], "momentum_angular_error_rel")):
        if cons.get(key):
            P = momentum @ np.asarray(cons[key]).T
            out[name] = np.linalg.norm(P - P[0], axis=1) / scale
    return out


def trajectory_errors(com: np.ndarray, quat: np.ndarray, com_ref: np.ndarray, quat_ref: np.ndarray):
    """Per-sample max over bodies of the COM error (m) and the orientation error (rad).

    The orientation error is the angle of R_ref^T R, ``2 atan2(|v|, |w|)`` of the
    relative quaternion (an arccos form cannot resolve below ~1.5e-8 rad).
    """
    com_err = np.linalg.norm(com - com_ref, axis=-1).max(axis=-1)
    R = lie.quaternion_to_rotation(quat)
    Rr = lie.quaternion_to_rotation(quat_ref)
    rel = np.swapaxes(Rr, -1, -2) @ R
    ang = lie.rotation_angle(rel).max(axis=-1)
    return com_err, ang
