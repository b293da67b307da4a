"""Worked example: a universal joint whose two axes meet at 60 degrees instead of 90.

A universal joint is a product of two subgroups, SO(2) about ``axis1`` then
SO(2) about ``axis2`` (paper 001 §3.2.1); the product is not itself a
subgroup, but each factor is, which is all a joint type must satisfy.  Import
this module (or name it in REDHAM_PLUGINS) and the type ``skew_universal`` is
registered: every registry-parametrised test checks it, engines compose it
where they can, and a URDF may use ``<joint type="skew_universal">``.
"""
import numpy as np

from redham.reduction.joints import JointType, register_joint_type, so2

ANGLE = np.deg2rad(60.0)


def skew_universal(angle: float = ANGLE) -> JointType:
    """``R_X(t1) R_a(t2)`` with ``a = (cos angle, sin angle, 0)``; q = 0 is the joint frame."""
    a1 = (1.0, 0.0, 0.0)
    a2 = (np.cos(angle), np.sin(angle), 0.0)
    return JointType("skew_universal", (so2(a1, "SO(2)_1"), so2(a2, "SO(2)_2")),
                     {"axis1": a1, "axis2": a2, "angle": float(angle)})


register_joint_type("skew_universal", skew_universal)
