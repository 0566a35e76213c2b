"""The feet of a robot from its collision geometry: the footprint of each sole in its sole frame.

The simulation stands the robot on one box per sole (`stsopt.sim.mjcf`). Its length and width
come from the problem (`zmp.foot_edges`, `zmp.foot_width`) or, when these are not given, from
the robot: the collision geometry (Pinocchio's `GeometryModel`, read from the URDF) on the link
of each sole frame, expressed in the sole frame, and its points within `FOOTPRINT_LAYER` of the
lowest one (the part that touches the floor). Meshes count by their vertices, primitives (box,
sphere, cylinder, ...) by the corners of their local bounding box. `resolve_feet` writes the
result into the problem when the NLP is built, so the artifact carries the numbers the
simulation uses.

Refused (`RobotError`, one line asking for `zmp.foot_edges` and `zmp.foot_width`): a sole
link without collision geometry, a footprint wider than long (the sole frame's x axis must
point forward; iCub's Collada feet, `up_axis` Y_UP, are read unrotated and come out sideways),
a sole frame more than `SOLE_FRAME_GAP` above or below the bottom of its geometry, and two
feet whose footprints differ by more than `FEET_MISMATCH`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stsopt.errors import RobotError
from stsopt.model.robot import Robot
from stsopt.problem.settings import Problem

#: thickness of the layer above the lowest point of the foot geometry that counts as the footprint [m]
FOOTPRINT_LAYER = 0.005
#: largest distance of the sole frame from the bottom of its foot geometry [m]
SOLE_FRAME_GAP = 0.01
#: largest difference between the two feet's edges or widths [m]
FEET_MISMATCH = 0.01
#: what a refusal asks for
SET_FEET = "set zmp.foot_edges = [back, front] and zmp.foot_width [m] in the problem"


@dataclass(frozen=True)
class Footprint:
    """The part of a foot's collision geometry that touches the floor, in its sole frame [m].

    Attributes:
        frame: the sole frame's name.
        back: smallest x.
        front: largest x.
        right: smallest y.
        left: largest y.
        bottom: z of the lowest point (0 when the sole frame is on the sole).
        geometries: names of the collision geometries measured.
    """

    frame: str
    back: float
    front: float
    right: float
    left: float
    bottom: float
    geometries: tuple[str, ...]

    @property
    def length(self) -> float:
        """Extent along the sole frame's x [m]."""
        return self.front - self.back

    @property
    def width(self) -> float:
        """Extent along the sole frame's y [m]."""
        return self.left - self.right


def _local_points(geometry) -> np.ndarray:
    """Points bounding a coal geometry in its own frame: mesh vertices, else its local box corners."""
    if hasattr(geometry, "vertices") and getattr(geometry, "num_vertices", 0):
        return np.asarray(geometry.vertices(), dtype=float).reshape(-1, 3)
    if hasattr(geometry, "points") and getattr(geometry, "num_points", 0):  # a convex hull
        return np.asarray(geometry.points(), dtype=float).reshape(-1, 3)
    geometry.computeLocalAABB()
    lo, hi = np.asarray(geometry.aabb_local.min_), np.asarray(geometry.aabb_local.max_)
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def foot_points(robot: Robot, frame_id: int) -> tuple[np.ndarray, tuple[str, ...]]:
    """The collision geometry on the link of a sole frame, as points in that frame [m].

    Returns:
        (points, n x 3; names of the geometries).

    Raises:
        RobotError: the robot has no collision model or no geometry on that link.
    """
    frame = robot.model.frames[frame_id]
    geometries = [] if robot.collision_model is None else [
        g for g in robot.collision_model.geometryObjects if g.parentJoint == frame.parentJoint]
    if not geometries:
        raise RobotError(f"robot.soles: {frame.name} of {robot.name} has no collision geometry on its link, so the "
                         f"simulation cannot size its sole box: {SET_FEET}")
    points = []
    for g in geometries:
        in_sole = frame.placement.actInv(g.placement)  # both placements are in the parent joint's frame
        points.append(_local_points(g.geometry) @ in_sole.rotation.T + in_sole.translation)
    return np.vstack(points), tuple(g.name for g in geometries)


def sole_footprint(robot: Robot, frame_id: int) -> Footprint:
    """The footprint (points within `FOOTPRINT_LAYER` of the lowest) of a sole frame's foot."""
    points, names = foot_points(robot, frame_id)
    bottom = float(points[:, 2].min())
    low = points[points[:, 2] <= bottom + FOOTPRINT_LAYER]
    return Footprint(frame=robot.model.frames[frame_id].name, back=float(low[:, 0].min()),
                     front=float(low[:, 0].max()), right=float(low[:, 1].min()), left=float(low[:, 1].max()),
                     bottom=bottom, geometries=names)


def robot_feet(robot: Robot) -> tuple[float, float, float]:
    """(back, front, width) of the robot's feet from their collision geometry [m], both soles averaged.

    Raises:
        RobotError: see the module docstring (each asks for `zmp.foot_edges` and `zmp.foot_width`).
    """
    prints = [sole_footprint(robot, f) for f in robot.sole_frames]
    for fp in prints:
        if abs(fp.bottom) > SOLE_FRAME_GAP:
            raise RobotError(f"robot.soles: {fp.frame} of {robot.name} is {-fp.bottom:+.3f} m from the bottom of its "
                             f"collision geometry (expected within {SOLE_FRAME_GAP:g} m: the sole frame on the sole); "
                             f"{SET_FEET}")
        if fp.width > fp.length:
            raise RobotError(f"robot.soles: the collision geometry of {fp.frame} of {robot.name} is wider "
                             f"({fp.width:.3f} m along y) than long ({fp.length:.3f} m along x) in the sole frame, "
                             f"whose x axis must point forward; {SET_FEET}")
    a, b = prints
    diff = max(abs(a.back - b.back), abs(a.front - b.front), abs(a.width - b.width))
    if diff > FEET_MISMATCH:
        raise RobotError(f"robot.soles: the feet of {robot.name} differ by {diff:.3f} m (footprints {a.frame} "
                         f"[{a.back:.3f}, {a.front:.3f}] x {a.width:.3f} m, {b.frame} [{b.back:.3f}, {b.front:.3f}] x "
                         f"{b.width:.3f} m; expected within {FEET_MISMATCH:g} m); {SET_FEET}")
    return (0.5 * (a.back + b.back), 0.5 * (a.front + b.front), 0.5 * (a.width + b.width))


def resolve_feet(problem: Problem, robot: Robot) -> Problem:
    """`problem` with `zmp.foot_edges` and `zmp.foot_width` filled from the robot's feet where not given
    (`robot_feet`); unchanged when both are given."""
    if problem.zmp.foot_edges and problem.zmp.foot_width > 0:
        return problem
    back, front, width = robot_feet(robot)
    values = {}
    if not problem.zmp.foot_edges:
        values["zmp.foot_edges"] = [round(back, 4), round(front, 4)]
    if problem.zmp.foot_width <= 0:
        values["zmp.foot_width"] = round(width, 4)
    return problem.with_overrides(values)
