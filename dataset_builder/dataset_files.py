"""The data and video files a LeRobotDataset v3.0 lists in `meta/episodes`, and which of them are missing.

Given a local root, lerobot fetches from the Hub whatever file it cannot find there, so a deleted data
parquet surfaces as a Hub error ("OfflineModeIsEnabled", "Connection refused"). Every robodesc reader of
a local dataset (the validator, the captioner's loader) checks the files first and names the missing one.
"""

from __future__ import annotations

import json
from pathlib import Path


def listed_files(root: Path) -> list[str]:
    """The data and video files (relative to `root`) that the dataset's `meta/episodes` refers to.

    Raises:
        OSError, ValueError, KeyError: `meta/info.json` or a `meta/episodes` file is missing or unreadable.
    """
    import pyarrow.parquet as pq

    info = json.loads((root / "meta" / "info.json").read_text())
    video_keys = [k for k, f in info["features"].items() if f.get("dtype") == "video"]
    files: set[str] = set()
    for path in sorted((root / "meta" / "episodes").rglob("*.parquet")):
        columns = ["data/chunk_index", "data/file_index"]
        columns += [f"videos/{k}/{c}" for k in video_keys for c in ("chunk_index", "file_index")]
        table = pq.read_table(path, columns=columns).to_pydict()
        for chunk, file in zip(table["data/chunk_index"], table["data/file_index"], strict=True):
            files.add(info["data_path"].format(chunk_index=chunk, file_index=file))
        for key in video_keys:
            pairs = zip(table[f"videos/{key}/chunk_index"], table[f"videos/{key}/file_index"], strict=True)
            files.update(
                info["video_path"].format(video_key=key, chunk_index=c, file_index=f) for c, f in pairs
            )
    return sorted(files)


def missing_files_message(root: Path) -> str | None:
    """What a local dataset at `root` lacks, in one line naming the files; None when nothing is missing.

    A dataset whose meta files themselves cannot be read is left to the caller's own loading error.
    """
    try:
        listed = listed_files(root)
    except (OSError, ValueError, KeyError):
        return None
    missing = [f for f in listed if not (root / f).is_file()]
    if not missing:
        return None
    more = f" and {len(missing) - 3} more" if len(missing) > 3 else ""
    return (
        f"{root} is incomplete: {len(missing)} of the {len(listed)} data and video files that meta/episodes "
        f"lists are missing: {', '.join(missing[:3])}{more}"
    )
