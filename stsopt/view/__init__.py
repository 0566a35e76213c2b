"""Seeing manifolds and rollouts: the browser viewer (`stsopt view`) and rollout videos.

- `posture`: what the viewer shows of a manifold at a force (s, q, CoM, static ZMP and margin,
  hands, joints against limits), numbers only;
- `app`: the web page on Pinocchio's `ViserVisualizer` (viser), one lane per manifold or recording;
- `video`: MP4 videos of recorded rollouts (MuJoCo offscreen rendering, imageio's ffmpeg).

Nothing heavy is imported here: viser, MuJoCo and imageio load inside the functions that need them.
"""
