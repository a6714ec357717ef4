"""The sha256 of a checkpoint's vocabulary and weights, written when it is saved and checked when loaded.

A changed ``tokenizer.json`` (two words swapped) loads without error and silently changes every sentence
the model writes; a truncated ``model.safetensors`` fails deep inside safetensors. ``write_checksums``
records both files' sha256 in ``checksums.json`` beside them; ``verify_checksums`` refuses a file that
does not match, by name, and a weights file that safetensors cannot open (a checkpoint saved before the
checksums existed has only that check).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from robodesc.constants import CHECKSUMS_FILE, TOKENIZER_FILE, WEIGHTS_FILE

CHECKED_FILES = (WEIGHTS_FILE, TOKENIZER_FILE)


class CheckpointIntegrityError(ValueError):
    """A checkpoint file changed or damaged since it was saved; the message names the file."""


def sha256_of(path: Path) -> str:
    """The sha256 of a file, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_checksums(folder: str | Path) -> None:
    """Writes ``checksums.json``: the sha256 of each of ``CHECKED_FILES`` present in ``folder``."""
    folder = Path(folder)
    sums = {name: sha256_of(folder / name) for name in CHECKED_FILES if (folder / name).is_file()}
    (folder / CHECKSUMS_FILE).write_text(json.dumps({"sha256": sums}, indent=2) + "\n", encoding="utf-8")


def verify_checksums(folder: str | Path) -> None:
    """Checks the checkpoint files in ``folder`` against ``checksums.json`` (when there is one).

    Raises:
        CheckpointIntegrityError: A recorded file is missing or differs from its sha256, ``checksums.json``
            is unreadable, or ``model.safetensors`` cannot be opened (truncated, not safetensors).
    """
    from safetensors import SafetensorError, safe_open

    folder = Path(folder)
    manifest = folder / CHECKSUMS_FILE
    if manifest.is_file():
        try:
            sums = json.loads(manifest.read_text(encoding="utf-8"))["sha256"]
        except (ValueError, KeyError, TypeError) as e:
            raise CheckpointIntegrityError(f"{manifest} is not readable ({e}).") from None
        for name, digest in sums.items():
            path = folder / name
            if not path.is_file():
                raise CheckpointIntegrityError(f"{path} is missing (listed in {CHECKSUMS_FILE}).")
            if sha256_of(path) != digest:
                raise CheckpointIntegrityError(
                    f"{path} does not match the sha256 recorded when the checkpoint was saved "
                    f"({CHECKSUMS_FILE}): it was changed or damaged since; restore it or retrain."
                )
    weights = folder / WEIGHTS_FILE
    if weights.is_file():
        try:
            with safe_open(weights, "pt"):
                pass
        except (SafetensorError, OSError) as e:
            raise CheckpointIntegrityError(
                f"{weights} cannot be read ({e}): truncated or not safetensors."
            ) from None
