"""Data side of the captioner: dataset loader over LeRobotDataset, feature caches and the vocabulary.

``EpisodeIndex`` (episodes.py) indexes a dataset's episodes; ``CaptionDataset`` (dataset.py) turns them into
model inputs; cache.py keeps frozen-backbone regions and frames beside the dataset; vocab.py is the
vocabulary saved with the model.
"""

from robodesc.data.dataset import (
    BATCH_EPISODE,
    BATCH_REFERENCES,
    CaptionChoice,
    CaptionDataset,
    DataNeeds,
    EpochBatchSampler,
    build_vocabulary,
    collate,
    to_device,
)
from robodesc.data.episodes import (
    DatasetConfig,
    DatasetFormatError,
    EpisodeIndex,
    JointSampling,
    resample_joints,
)
from robodesc.data.vocab import Vocabulary

__all__ = [
    "BATCH_EPISODE",
    "BATCH_REFERENCES",
    "CaptionChoice",
    "CaptionDataset",
    "DataNeeds",
    "DatasetConfig",
    "DatasetFormatError",
    "EpisodeIndex",
    "EpochBatchSampler",
    "JointSampling",
    "Vocabulary",
    "build_vocabulary",
    "collate",
    "resample_joints",
    "to_device",
]
