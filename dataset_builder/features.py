"""The single feature schema of robodesc datasets (LeRobotDataset v3.0).

Every key the dataset carries is named here once; `dataset_builder.record` creates datasets from
`features(camera_size)`, `dataset_builder.validate` and `robodesc.data` read them back by these names.
"""

from __future__ import annotations

from dataset_builder.world.sim import STATE_NAMES

OBS_STATE = "observation.state"
ACTION = "action"
CAMERA = "front"
OBS_IMAGE = f"observation.images.{CAMERA}"
TAGS = "annotation.tags"  # JSON object: Table 4.1's tags of the episode (with "task")
CAPTIONS = "annotation.captions"  # JSON list: the 4 paraphrases (the canonical sentence is `task`)
SEED = "episode.seed"  # the seed that regenerates the episode
TASK = "task"
LANGUAGE_PERSISTENT = "language_persistent"
ROBOT_TYPE = "bimanual_ur5e"
PROVENANCE_FILE = "robodesc.json"  # in meta/: versions, record config, scene constants
CODEC = "libsvtav1"  # lerobot's default; never "auto" (it picks h264_nvenc and fails without a GPU)


def features(camera_size: int = 128) -> dict[str, dict]:
    """The `features` argument of `LeRobotDataset.create` for a given camera size."""
    return {
        OBS_STATE: {"dtype": "float32", "shape": (14,), "names": list(STATE_NAMES)},
        ACTION: {"dtype": "float32", "shape": (14,), "names": list(STATE_NAMES)},
        OBS_IMAGE: {
            "dtype": "video",
            "shape": (camera_size, camera_size, 3),
            "names": ["height", "width", "channels"],
        },
        TAGS: {"dtype": "string", "shape": (1,), "names": None},
        CAPTIONS: {"dtype": "string", "shape": (1,), "names": None},
        SEED: {"dtype": "int64", "shape": (1,), "names": None},
    }


REQUIRED_KEYS = (OBS_STATE, ACTION, OBS_IMAGE, TAGS, CAPTIONS, SEED)
