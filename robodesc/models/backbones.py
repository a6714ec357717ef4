"""The from-scratch image backbone that turns one RGB frame into a grid of region features.

``SmallCNN``: 4 stride-2 3x3 convolutions, trained end to end with the captioner (~390k parameters at the
default widths), 5 x 5 = 25 regions per image by default (the thesis' 25 regions of interest). The frozen
EfficientNet-Lite0 whose regions the loader caches is ``robodesc.data.regions.EfficientNetLite0Regions``.
"""

from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor, nn


class SmallCNN(nn.Module):
    """Small from-scratch CNN: stride-2 conv blocks, then adaptive average pooling to a region grid.

    Args:
        channels: Output channels of the conv blocks; each block halves the resolution.
        grid: Side of the output region grid (``grid**2`` regions per image).
    """

    def __init__(self, channels: Sequence[int] = (32, 64, 128, 256), grid: int = 5) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c_in = 3
        for c_out in channels:
            # GroupNorm instead of BatchNorm: batch-independent, so MC-dropout passes and tiny batches
            # behave like training.
            layers += [
                nn.Conv2d(c_in, c_out, kernel_size=3, stride=2, padding=1),
                nn.GroupNorm(min(8, c_out), c_out),
                nn.ReLU(inplace=True),
            ]
            c_in = c_out
        self.convs = nn.Sequential(*layers)
        self.pool = nn.AdaptiveAvgPool2d(grid)
        self.out_dim = c_in
        self.n_regions = grid * grid

    def forward(self, images: Tensor) -> Tensor:
        """Encode images into region features.

        Args:
            images: (N, 3, H, W) float RGB in [0, 1].

        Returns:
            (N, grid**2, C) region features, row-major over the grid.
        """
        x = self.convs(images * 2.0 - 1.0)  # (N, C, H/16, W/16)
        x = self.pool(x)  # (N, C, grid, grid)
        return x.flatten(2).transpose(1, 2)  # (N, grid*grid, C)
