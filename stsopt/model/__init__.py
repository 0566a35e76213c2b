"""The robot model: Pinocchio robot, symbolic kinematics, left/right coordination, static ZMP, MuJoCo model, the feet from the collision geometry."""

