"""The simulated world: a robosuite scene compiled once and stepped with MuJoCo directly.

Importing this package sets `MUJOCO_GL=egl` (offscreen rendering on a headless CPU machine; osmesa does
not work here) unless the user chose a backend, and silences robosuite's import-time warnings about
private macros and optional robot packages, and PyOpenGL's note that its optional accelerator is absent.
"""

import logging
import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 (lerobot's video encoder): errors only
# llvmpipe rasterises in the calling thread: at 128 px its worker threads only add hand-offs beside
# parallel recorders (the pixels are identical either way)
os.environ.setdefault("LP_NUM_THREADS", "0")
logging.getLogger("robosuite_logs").addFilter(lambda r: r.levelno >= logging.ERROR)
logging.getLogger("OpenGL.acceleratesupport").setLevel(logging.WARNING)
