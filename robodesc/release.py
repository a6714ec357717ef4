r"""Release a trained checkpoint as a small folder: weights in float16, its config, vocabulary and card.

    python -m robodesc.release --checkpoint=outputs/study/rows/ours_both/seed0/train/checkpoints/001000 \
        --results=outputs/study/rows/ours_both/seed0/eval_test/results.json \
        --output_dir=models/robodesc-captioner

The learned weights are stored in float16 (half the size; the captioner's outputs move by float16
rounding only); buffers (the fitted data statistics) stay float32. `from_pretrained` loads the folder as
any checkpoint: the weights are cast back to the model's float32 on load. The folder also gets the
checkpoint's `train_config.json` and `training_data.json` (so evaluation still refuses datasets that
share its training seeds), fresh checksums, its results and its model card.
"""

from __future__ import annotations

import logging
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import draccus
from safetensors.torch import load_file, save_file

from dataset_builder.cli import cli_main
from robodesc.checksums import write_checksums
from robodesc.constants import CONFIG_FILE, TOKENIZER_FILE, TRAIN_CONFIG_FILE, WEIGHTS_FILE
from robodesc.evaluate import CheckpointError, load_checkpoint
from robodesc.provenance import TRAINING_DATA_FILE

logger = logging.getLogger(__name__)

RESULTS_FILE = "results.json"


@dataclass
class ReleaseConfig:
    """Configuration of ``python -m robodesc.release``.

    Attributes:
        checkpoint: The checkpoint folder to release.
        results: A ``results.json`` of ``robodesc.evaluate`` for it (copied and put on the card).
        output_dir: The release folder (must not exist, or hold an earlier release).
    """

    # Checkpoint folder
    checkpoint: str
    # results.json of robodesc.evaluate on that checkpoint
    results: str
    # Release folder
    output_dir: str = "models/robodesc-captioner"


def release(cfg: ReleaseConfig) -> Path:
    """Write the release folder; returns it.

    Raises:
        CheckpointError: If ``checkpoint`` is not a robodesc checkpoint.
        FileNotFoundError: If ``results`` does not exist.
        FileExistsError: If ``output_dir`` exists and is not an earlier release.
    """
    src, out, results = Path(cfg.checkpoint), Path(cfg.output_dir), Path(cfg.results)
    model, _ = load_checkpoint(str(src))  # refuses anything that is not a loadable checkpoint
    if not results.is_file():
        raise FileNotFoundError(f"--results={results} does not exist.")
    buffers = {name for name, _ in model.named_buffers()}
    weights = load_file(src / WEIGHTS_FILE)
    half = {k: (v.half() if v.is_floating_point() and k not in buffers else v) for k, v in weights.items()}
    if out.exists() and not (out / RESULTS_FILE).is_file():
        raise FileExistsError(f"--output_dir={out} exists and is not a release; choose another folder.")
    stage = out.with_name(f".{out.name}.releasing")
    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir(parents=True)
    save_file(half, stage / WEIGHTS_FILE)
    (stage / WEIGHTS_FILE).chmod(0o644)
    for name in (CONFIG_FILE, TOKENIZER_FILE, TRAIN_CONFIG_FILE, TRAINING_DATA_FILE):
        if (src / name).is_file():
            shutil.copy2(src / name, stage / name)
    shutil.copy2(results, stage / RESULTS_FILE)
    write_checksums(stage)
    from cards.model_card import write_model_card

    write_model_card(stage, stage / RESULTS_FILE, stage / "README.md")
    if out.exists():  # an earlier release, replaced only once the new one is complete
        shutil.rmtree(out)
    stage.rename(out)
    size = (out / WEIGHTS_FILE).stat().st_size / 1e6
    logger.info("Released %s (%.1f MB of weights) into %s", src, size, out)
    return out


@cli_main(CheckpointError, FileNotFoundError, FileExistsError)
def main(argv: list[str] | None = None) -> int:
    """CLI entry point (``python -m robodesc.release --help``)."""
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    cfg = draccus.parse(ReleaseConfig, args=argv)
    try:
        print(release(cfg))  # noqa: T201
    except (CheckpointError, FileNotFoundError, FileExistsError) as e:
        logger.error("%s", e)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
