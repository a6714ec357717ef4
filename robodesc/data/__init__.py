"""Data side of the captioner: dataset loader over LeRobotDataset and the caption vocabulary."""
