"""Static zero-moment point (ZMP) along the sagittal axis x [m].

The robot stands still (static condition), gravity acts at the CoM, and the
human applies a force at the hands, split equally over the hand frames
(horizontal `fx` forward, vertical `fz` upward, both totals over the hands).
The ground reaction cancels the moment about the y axis at the ZMP:

    full (paper eq. 1):       x_zmp = (m g x_com + fx z_hand - fz x_hand) / (m g - fz)
    simplified (paper eq. 2): x_zmp = x_com + fx z_hand / (m g)

with `z_hand`, `x_hand` the mean height and x-position of the hands, and
g = 9.81 m/s^2 (the paper writes g = -9.81 and the same formulas with signs
flipped). The simplified form is affine in the force: x_com + b fx with
b = z_hand / (m g). All functions accept NumPy arrays or CasADi expressions.
"""

from __future__ import annotations

GRAVITY = 9.81  # [m/s^2]


def zmp_simplified(com_x, hand_z, fx, mass: float):
    """Simplified static ZMP [m] (eq. 2): CoM x [m], mean hand height [m], force [N], mass [kg]."""
    return com_x + fx * hand_z / (mass * GRAVITY)


def zmp_full(com_x, hand_x, hand_z, fx, fz, mass: float):
    """Full static ZMP [m] (eq. 1) with a vertical hand force `fz` [N] (positive up)."""
    weight = mass * GRAVITY
    return (weight * com_x + fx * hand_z - fz * hand_x) / (weight - fz)


def zmp(model: str, com_x, hand_x, hand_z, fx, vertical_ratio: float, mass: float):
    """Static ZMP [m] for the problem's `zmp.model`; `fz = vertical_ratio * fx`."""
    if model == "full":
        return zmp_full(com_x, hand_x, hand_z, fx, vertical_ratio * fx, mass)
    return zmp_simplified(com_x, hand_z, fx, mass)
