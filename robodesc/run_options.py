"""Options of how a command runs, not of what it computes: shared by the configs of the commands."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(kw_only=True)
class RunOptions:
    """``--num_threads`` and ``--progress`` of a command: its speed and its output, never its results.

    Keyword-only, so that a config mixing them in keeps its own required fields (a dataset, a checkpoint).
    """

    # torch CPU threads (per process)
    num_threads: int = 1
    # Show progress bars
    progress: bool = True
