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
LANGUAGE_PERSISTENT = "language_persistent"  # lerobot's language columns, filled after finalize()
LANGUAGE_EVENTS = "language_events"
ROBOT_TYPE = "bimanual_ur5e"
PROVENANCE_FILE = "robodesc.json"  # in meta/: versions, record config, scene constants
# The camera's video codec: libx264 at crf 23, preset veryfast, a keyframe every 2 frames (lerobot's g).
# lerobot's default SVT-AV1 (crf 30, preset 12) spends most of an episode's encode setting up its
# encoder: on two real 69-frame 128 px episodes it took 0.32 CPU-s per episode against 0.04 s here, for
# files of the same size (~1.5 kB a frame) and a higher PSNR (35.7 against 35.3 dB). Never "auto": it
# picks h264_nvenc and fails without a GPU. Datasets recorded in AV1 keep it when resumed (`encoder_for`).
CODEC = "h264"
CRF = 23
PRESET = "veryfast"
LEGACY_CODEC = "libsvtav1"  # what datasets recorded before the switch hold ("av1" in their info.json)


def camera_codec(info: dict) -> str | None:
    """The camera video's codec named in a dataset's meta/info.json ("h264", "av1"), None before any video."""
    return (info["features"][OBS_IMAGE].get("info") or {}).get("video.codec")


def check_codec(info: dict) -> None:
    """Checks that this recorder can add episodes to a dataset of meta/info.json `info` in its own codec.

    Raises:
        ValueError: The dataset's camera is in a codec this recorder does not write.
    """
    codec = camera_codec(info)
    if codec not in (None, "h264", "av1"):
        raise ValueError(
            f"its camera video is {codec!r}; this recorder writes h264 (or av1 to older datasets)"
        )


def encoder_for(info: dict | None = None):
    """The `RGBEncoderConfig` that episodes of a dataset are encoded with.

    Args:
        info: The dataset's meta/info.json to add to (its camera's `video.codec`), None for a new dataset.

    Raises:
        ValueError: The dataset's camera is in a codec this recorder does not write.
    """
    from lerobot.configs import RGBEncoderConfig

    if info is not None:
        check_codec(info)
    if info is not None and camera_codec(info) == "av1":
        return RGBEncoderConfig(vcodec=LEGACY_CODEC)
    return RGBEncoderConfig(vcodec=CODEC, crf=CRF, preset=PRESET)


def features(camera_size: int = 128, language: bool = True) -> dict[str, dict]:
    """The `features` argument of `LeRobotDataset.create` for a given camera size.

    `language=False` (a policy rollout, `--language false`): no tags and captions.
    """
    out = {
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
    return out if language else {k: v for k, v in out.items() if k not in LABELS}


LABELS = (TAGS, CAPTIONS)  # what a recording without language (`--language false`) lacks
REQUIRED_KEYS = (OBS_STATE, ACTION, OBS_IMAGE, TAGS, CAPTIONS, SEED)
ROLLOUT_KEYS = tuple(k for k in REQUIRED_KEYS if k not in LABELS)
