"""A local LeRobotDataset opened for ``EpisodeIndex``: lerobot's metadata, the frames' columns from the files.

``LeRobotDataset`` first converts every parquet file of ``data/`` into a ``datasets`` cache (about a second
and a half for 200 episodes, in every process that opens the dataset); the index reads only a few small
columns, so it takes them straight from the files, in lerobot's order (``chunk-*/file-*.parquet``, sorted).
A column it did not read at first (the language rows) is read when asked for.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa

# The columns ``EpisodeIndex`` reads of every frame (those a dataset lacks are skipped).
INDEX_COLUMNS = ("index", "episode_index", "timestamp")


@dataclass
class LocalFrames:
    """The parts of a local ``LeRobotDataset`` that ``EpisodeIndex`` reads (``meta``, ``root``, ``column``).

    Attributes:
        meta: lerobot's ``LeRobotDatasetMetadata``.
        root: The dataset folder.
        files: Its frames' parquet files, in order.
        table: The columns read so far, every file's rows in order.
        names: Every column the files hold (read once, from the first file's schema).
    """

    meta: Any
    root: Path
    files: list[Path]
    table: pa.Table = field(repr=False)
    names: frozenset[str] = frozenset()

    @classmethod
    def open(
        cls, repo_id: str, root: Path, columns: tuple[str, ...], revision: str | None = None
    ) -> LocalFrames:
        """The metadata of ``root`` and its frames' ``columns`` that exist, with ``INDEX_COLUMNS``."""
        import pyarrow.parquet as pq
        from lerobot.datasets import LeRobotDatasetMetadata

        meta = LeRobotDatasetMetadata(repo_id, root=root, revision=revision)
        files = sorted((Path(root) / "data").glob("*/*.parquet"))
        if not files:
            raise FileNotFoundError(f"{root}/data holds no parquet file")
        wanted = dict.fromkeys(INDEX_COLUMNS + columns)
        names = [n for n in wanted if n in meta.features or n in INDEX_COLUMNS]
        return cls(meta, Path(root), files, _read(files, names), frozenset(pq.read_schema(files[0]).names))

    def column(self, name: str) -> pa.ChunkedArray | None:
        """Column ``name`` of every frame (read from the files on first use), or None if they have none."""
        if name not in self.table.column_names:
            if name not in self.names:
                return None
            self.table = self.table.append_column(name, _read(self.files, [name]).column(name))
        return self.table.column(name)


def _read(files: list[Path], columns: list[str]) -> pa.Table:
    import pyarrow.parquet as pq

    return pa.concat_tables([pq.read_table(f, columns=columns) for f in files])
