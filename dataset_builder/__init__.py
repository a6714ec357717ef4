"""Simulation to LeRobotDataset: world, tasks, language, recorder, validation.

Importing any part of the package sets `MUJOCO_GL=egl` (offscreen rendering on a headless CPU machine;
osmesa does not work here) unless the user chose a backend, before anything imports MuJoCo.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
