"""The one check of a recording's root, settings and lock before any work, for every recorder.

`claim_root` is what the one-process recorder, each shard of a sharded recording and the sharded
recorder itself start with: it refuses a bad `--root` within seconds (a regular file, a folder that is
not a robodesc dataset, a dataset of other settings, physics or camera codec, a root another recorder
is writing), before a lock file, a dataset or a shard is made. `check_sharded` adds what only the sharded
recorder needs: it merges into a new folder, and the shards already there must be of the same settings.

The lock is a POSIX record lock (`fcntl.lockf`) on `<root>.lock`: it belongs to the process that took it,
so a process forked while it is held (datatrove's multiprocessing manager) does not keep it after a kill
of its parent; a second claim of the same root in the same process is refused by a registry.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from dataset_builder import features as F
from dataset_builder.provenance import check_can_add
from dataset_builder.record_config import RecordConfig, RecordError, RecordMismatchError

_HELD: set[Path] = set()  # roots this process holds the lock of


def _lock_path(root: Path) -> Path:
    return root.with_name(root.name + ".lock")


def check_path(root: Path) -> None:
    """Checks that a recorder can make `root` (and its lock file beside it): no file in the way, writable.

    Raises:
        RecordError: The root (or a folder above it) is a file, or cannot be written.
    """
    if root.exists() and not root.is_dir():
        raise RecordError(f"--root {root} is a file, not a folder; choose a new or empty folder")
    existing = next(p for p in (root, *root.parents) if p.exists())
    if not existing.is_dir():
        raise RecordError(f"--root {root}: {existing} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise RecordError(f"--root {root}: {existing} is not writable")


def check_root(cfg: RecordConfig) -> dict | None:
    """Checks that `cfg` may record into its root; returns the provenance of the dataset there, if any.

    Raises:
        RecordError: See `check_path`; or the root is a non-empty folder that is not a robodesc dataset.
        RecordMismatchError: The root holds a dataset of other settings, physics or camera codec.
    """
    root = cfg.dataset_root()
    check_path(root)
    if not root.is_dir() or not any(root.iterdir()):
        return None  # a new or empty folder
    if not (root / "meta" / F.PROVENANCE_FILE).is_file() or not (root / "meta" / "info.json").is_file():
        raise RecordError(
            f"--root {root} exists and is not a robodesc dataset (no meta/{F.PROVENANCE_FILE}); "
            "choose an empty or new folder. Nothing was changed."
        )
    return check_can_add(root, cfg)


@contextlib.contextmanager
def root_lock(root: Path, wait: bool = False) -> Iterator[None]:
    """Holds an exclusive lock on `root` (the file `<root>.lock` beside it) while one recorder writes it.

    Args:
        root: The dataset root.
        wait: Block until the lock is free (a shard whose previous, orphaned writer is finishing its
            episode); False: fail at once.

    Raises:
        RecordError: Another recorder holds the lock and `wait` is False (or this process holds it).
    """
    root = Path(os.path.abspath(root))
    lock = _lock_path(root)
    busy = f"another recorder is writing {root} (it holds {lock}); let it finish or stop it first"
    if root in _HELD:
        raise RecordError(busy)
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "w") as f:
        try:
            fcntl.lockf(f, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except OSError:  # EAGAIN or EACCES: held by another process
            raise RecordError(busy) from None
        _HELD.add(root)
        try:
            yield
        finally:
            _HELD.discard(root)
            fcntl.lockf(f, fcntl.LOCK_UN)


@contextlib.contextmanager
def claim_root(cfg: RecordConfig, wait: bool = False) -> Iterator[dict | None]:
    """Holds the lock of the root, checked (`check_root`); yields the provenance of a dataset there.

    The path is checked before the lock file is made (a file in the way leaves nothing behind); what the
    root holds is checked under the lock, where no other recorder is writing it (a shard's orphaned writer
    may be finishing its episode while this one waits).

    Raises:
        RecordError: See `check_root` and `root_lock`.
    """
    root = cfg.dataset_root()
    check_path(root)
    made = not _lock_path(root).exists()
    with root_lock(root, wait=wait):
        try:
            prov = check_root(cfg)
        except RecordError:
            if made:  # refused at once: leave no lock file beside the user's folder
                _lock_path(root).unlink(missing_ok=True)
            raise
        yield prov


def check_sharded(cfg: RecordConfig, prov: dict | None, shard_configs: list[RecordConfig]) -> bool:
    """The checks of a sharded recording beyond `check_root`; returns True when it is complete already.

    Args:
        cfg: The sharded recording.
        prov: What `check_root(cfg)` returned: the provenance of a dataset at the root, if any.
        shard_configs: The RecordConfig of each of its shards.

    Raises:
        RecordError: The root holds an unfinished dataset (the shards merge into a new folder only).
        RecordMismatchError: A shard already recorded holds other settings or physics.
    """
    if prov is not None:
        if prov.get("next_slot", 0) >= cfg.slots().stop:
            return True
        raise RecordError(
            f"--root {cfg.dataset_root()} holds a dataset of {prov.get('episodes_done')} episodes; a sharded "
            "recording merges its shards into a new folder: use another --root, or add to it without "
            "--workers. Nothing was changed."
        )
    for shard in shard_configs:
        if not (shard.dataset_root() / "meta" / F.PROVENANCE_FILE).is_file():
            continue  # not started, or unreadable: the shard's worker records it (again)
        try:
            check_can_add(shard.dataset_root(), shard)
        except RecordMismatchError:
            raise
        except RecordError:
            continue  # unreadable files: its worker moves them aside and records the shard again
    return False
