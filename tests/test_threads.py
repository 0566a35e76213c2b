"""Kinematics from several threads: the robot is a shared model, its Pinocchio data is per thread.

Issue 19, item 1: `Robot.place_root` wrote into one shared `pinocchio.Data`, so two threads
evaluating one manifold got configurations with the root of the other thread's s (0.22 m off).
"""

from __future__ import annotations

import threading

import numpy as np


def test_each_thread_gets_its_own_pinocchio_data(robot):
    seen = {}

    def grab(name):
        seen[name] = robot.thread_data()

    threads = [threading.Thread(target=grab, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert seen[0] is not seen[1]
    assert robot.thread_data() is robot.thread_data()  # one per thread, made once
    assert robot.thread_data() is not seen[0]


def test_two_threads_on_one_manifold_get_the_sequential_configurations(functional):
    """4000 calls each at s = 0 and s = 1 (the old shared data gave 1-5 wrong configurations)."""
    reference = {s: functional.configuration(s) for s in (0.0, 1.0)}
    assert np.abs(reference[0.0][:3] - reference[1.0][:3]).max() > 0.05  # the roots differ: a mix-up shows
    wrong = {0.0: 0, 1.0: 0}
    start = threading.Barrier(2)

    def run(s):
        start.wait()
        for _ in range(4000):
            if np.abs(functional.configuration(s) - reference[s]).max() > 1e-12:
                wrong[s] += 1

    threads = [threading.Thread(target=run, args=(s,)) for s in (0.0, 1.0)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert wrong == {0.0: 0, 1.0: 0}


def test_place_root_with_given_data_equals_thread_data(robot, rng):
    import pinocchio as pin

    q = robot.q_default.copy()
    lo, hi = robot.model.lowerPositionLimit[7:], robot.model.upperPositionLimit[7:]
    q[7:] = np.clip(q[7:] + 0.1 * rng.standard_normal(len(q) - 7), lo, hi)
    own = robot.create_data()
    placed = robot.place_root(q, own)
    np.testing.assert_allclose(placed, robot.place_root(q), atol=0, rtol=0)
    # independent check: the anchor sole is where the ground anchor says
    pin.framesForwardKinematics(robot.model, own, placed)
    np.testing.assert_allclose(own.oMf[robot.anchor_frame].homogeneous, robot.ground_anchor.homogeneous, atol=1e-12)
