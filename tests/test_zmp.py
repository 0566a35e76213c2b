"""ZMP formulas against an independent static wrench balance (numeric Pinocchio)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stsopt.model.zmp import GRAVITY, zmp_full, zmp_simplified


def wrench_balance_zmp(com, hands, fx, fz, mass):
    """Point p = (x, ., 0) on the ground where the moment about y of all applied forces
    plus the ground reaction vanishes: gravity at the CoM, fx/n and fz/n at each hand."""
    forces = [(np.asarray(com), np.array([0.0, 0.0, -mass * GRAVITY]))]
    forces += [(np.asarray(h), np.array([fx, 0.0, fz]) / len(hands)) for h in hands]
    total = sum(f for _, f in forces)
    reaction = -total

    def moment_y(x):
        p = np.array([x, 0.0, 0.0])
        m = sum(np.cross(r - p, f) for r, f in forces)
        return m[1]  # the reaction acts at p: no moment about p

    # moment_y is affine in x: solve m(x) = 0 from two evaluations
    m0, m1 = moment_y(0.0), moment_y(1.0)
    assert reaction[2] > 0  # the ground pushes up
    return -m0 / (m1 - m0)


def test_formulas_match_wrench_balance(robot, coordination, rng):
    data = robot.model.createData()
    mass = sum(i.mass for i in robot.model.inertias)
    hands = [robot.frame_id(n) for n in robot.settings.hands]
    for _ in range(20):
        qa = np.array([rng.uniform(j.lower, j.upper) for j in coordination.joints])
        q = robot.full_configuration(coordination.joints, qa)
        com = pin.centerOfMass(robot.model, data, q)
        pin.framesForwardKinematics(robot.model, data, q)
        pos = [data.oMf[h].translation.copy() for h in hands]
        fx, fz = rng.uniform(0, 200), rng.uniform(-150, 150)
        xh = np.mean([p[0] for p in pos])
        zh = np.mean([p[2] for p in pos])
        expected_full = wrench_balance_zmp(com, pos, fx, fz, mass)
        assert abs(zmp_full(com[0], xh, zh, fx, fz, mass) - expected_full) < 1e-12
        expected_simple = wrench_balance_zmp(com, pos, fx, 0.0, mass)
        assert abs(zmp_simplified(com[0], zh, fx, mass) - expected_simple) < 1e-12


def test_forward_pull_at_hand_height_shifts_zmp_forward():
    # facts.md: 200 N at ~0.76 m on 90.272 kg shifts the ZMP by ~0.17 m
    shift = zmp_simplified(0.0, 0.76, 200.0, 90.272)
    assert 0.16 < shift < 0.18
