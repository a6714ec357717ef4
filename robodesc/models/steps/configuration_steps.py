"""Configuration of the step segmenter (`robodesc.models.steps.modeling_steps.StepSegmenter`)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class StepsConfig:
    """A frame classifier over the joint trace, decoded along the experts' step orders.

    Attributes:
        hidden: Width of the input projection and of each direction of the GRU.
        layers: Bidirectional GRU layers.
        dropout: Dropout between the layers and before the classifier.
        fps: Frame rate of the traces it reads (the dataset's); times are frames / fps.
        n_classes: Frame classes (task x main robot x step); fixed by the experts' steps, checked on load.
    """

    # Width of the input projection and of each GRU direction
    hidden: int = 64
    # Bidirectional GRU layers
    layers: int = 2
    # Dropout between layers and before the classifier
    dropout: float = 0.1
    # Frame rate of the traces (the dataset's fps)
    fps: int = 5
    # Frame classes (task x main robot x step), set from the experts' steps
    n_classes: int = 0

    def __post_init__(self) -> None:
        if self.hidden < 1 or self.layers < 1:
            raise ValueError(f"`hidden` and `layers` must be >= 1. Got {self.hidden}, {self.layers}.")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"`dropout` must be in [0, 1). Got {self.dropout}.")
        if self.fps < 1:
            raise ValueError(f"`fps` must be >= 1. Got {self.fps}.")
