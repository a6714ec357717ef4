"""Test-wide environment: offline hub, private caches, headless rendering, one thread.

Set before anything imports mujoco, torch or huggingface_hub (pytest imports conftest first).
"""

import os
import tempfile

_TMP = tempfile.mkdtemp(prefix="robodesc-tests-")
os.environ["HF_HUB_OFFLINE"] = "1"  # an incomplete local root must never try the network
os.environ["HF_HOME"] = os.path.join(_TMP, "hf")
os.environ["HF_DATASETS_CACHE"] = os.path.join(_TMP, "hf", "datasets")
os.environ["HF_LEROBOT_HOME"] = os.path.join(_TMP, "lerobot")
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("SVT_LOG", "1")
