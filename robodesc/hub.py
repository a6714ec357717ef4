"""Publish a trained robodesc model to the Hugging Face Hub, and load one back. Nothing uploads unless asked.

    python -m robodesc.hub push --checkpoint outputs/study/rows/ours_both/train/checkpoints/last \
        --results outputs/study/rows/ours_both/eval/results.json --repo-id you/robodesc-captioner [--private]

    >>> from robodesc.hub import from_pretrained
    >>> model = from_pretrained("you/robodesc-captioner")  # doctest: +SKIP

A push checks the target (repo id, a token, not offline) and the checkpoint (it must load), renders the
model card (``cards.model_card``) in memory, stages a copy of ``config.json``, ``model.safetensors``,
``tokenizer.json``, ``checksums.json``, ``train_config.json``, ``results.json``, ``README.md`` (the card)
and the evaluation figures (``figures/``) in a temporary folder, then creates the model repo and uploads
that folder in one commit. The checkpoint folder is only read. A failure raises ``HubPushError`` naming the
repo, the step and the cause; the CLI exits 2 when the push was refused before any request and 1 when it
failed on the way.
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

from dataset_builder.cli import cli_main
from dataset_builder.push import upload_problem, what_failed
from robodesc.constants import CHECKSUMS_FILE, CONFIG_FILE, TOKENIZER_FILE, TRAIN_CONFIG_FILE, WEIGHTS_FILE
from robodesc.models import MODELS, RobodescModel
from robodesc.models.pretrained import read_checkpoint_config

logger = logging.getLogger(__name__)

RESULTS_FILE = "results.json"
CARD_FILE = "README.md"
# URL fragment of a Hub API call -> the step of the push it belongs to (for error messages).
_STEPS = {
    "/api/repos/create": "creating the repository",
    "/preupload/": "preparing the file upload",
    "/commit/": "committing files",
    "/api/validate-yaml": "validating the model card",
}


class HubPushError(RuntimeError):
    """The model was not (fully) uploaded; the message names the repo, the step and the cause.

    Attributes:
        refused: True when nothing was sent to the Hub (bad target, no token, not a checkpoint).
    """

    def __init__(self, message: str, refused: bool = False) -> None:
        super().__init__(message)
        self.refused = refused

    @property
    def exit_code(self) -> int:
        """The CLI's exit code: 2 refused before any request, 1 failed on the way."""
        return 2 if self.refused else 1


def check_target(repo_id: str) -> None:
    """Check, without any request, that an upload to the model repo ``repo_id`` can start.

    Raises:
        HubPushError: Malformed repo id, no token, or huggingface_hub in offline mode.
    """
    problem = upload_problem(repo_id)
    if problem is not None:
        raise HubPushError(problem, refused=True)


def stage(checkpoint: Path, results: dict | None, repo_id: str, folder: Path) -> list[str]:
    """Copy what is uploaded into ``folder`` (the checkpoint is only read); returns the relative paths."""
    from cards.model_card import FIGURES_DIR, render_model_card

    for name in (CONFIG_FILE, WEIGHTS_FILE, TOKENIZER_FILE, CHECKSUMS_FILE, TRAIN_CONFIG_FILE):
        if (checkpoint / name).is_file():
            shutil.copy2(checkpoint / name, folder / name)
    if results is not None:
        (folder / RESULTS_FILE).write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
        figures = [Path(p) for p in (results.get("figures") or {}).values() if Path(p).is_file()]
        if figures:
            (folder / FIGURES_DIR).mkdir()
            for path in figures:
                shutil.copy2(path, folder / FIGURES_DIR / path.name)
    render_model_card(checkpoint, results or {}, repo_id).save(folder / CARD_FILE)
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file())


def push_model(
    checkpoint: str | Path, repo_id: str, results: str | Path | None = None, private: bool = False
) -> str:
    """Upload a checkpoint with its card (and evaluation results) to the Hub model repo ``repo_id``.

    Args:
        checkpoint: Checkpoint folder, or a training ``output_dir`` (its ``checkpoints/last``).
        repo_id: Target model repository, ``namespace/name``; created if missing.
        results: ``results.json`` of ``robodesc.evaluate`` (metrics for the card's model-index, figures).
        private: Create the repository private (an existing repo keeps its visibility).

    Returns:
        The URL of the model repository.

    Raises:
        HubPushError: Refused (nothing was sent) or failed on the way (the repo may hold a partial upload).
    """
    import httpx
    from huggingface_hub import HfApi, constants

    from robodesc.evaluate import CheckpointError, load_checkpoint, resolve_checkpoint

    check_target(repo_id)
    try:
        folder = Path(resolve_checkpoint(checkpoint))
        if not folder.is_dir():
            raise CheckpointError(f"{checkpoint} is not a local checkpoint folder.")
        load_checkpoint(folder)  # it must load before anything is sent
    except CheckpointError as e:
        raise HubPushError(f"not uploading to {repo_id}: {e}", refused=True) from None
    metrics = None
    if results is not None:
        try:
            metrics = json.loads(Path(results).read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as e:
            raise HubPushError(
                f"not uploading to {repo_id}: cannot read {results}: {e}", refused=True
            ) from None
    kind = json.loads((folder / CONFIG_FILE).read_text(encoding="utf-8"))["type"]
    api = HfApi()
    with tempfile.TemporaryDirectory(prefix="robodesc-push-") as tmp:
        files = stage(folder, metrics, repo_id, Path(tmp))
        logger.info(
            "uploading %s (%s) to model repo %s on %s", folder, ", ".join(files), repo_id, constants.ENDPOINT
        )
        try:
            api.create_repo(repo_id, repo_type="model", private=private, exist_ok=True)
            api.upload_folder(
                repo_id=repo_id,
                repo_type="model",
                folder_path=tmp,
                commit_message=f"Upload robodesc {kind} model",
            )
        except (httpx.HTTPError, OSError, ValueError) as e:  # HfHubHTTPError is an httpx.HTTPError
            raise HubPushError(
                f"upload of {folder} to model repo {repo_id} on {constants.ENDPOINT} failed while "
                f"{what_failed(e, _STEPS)}. The checkpoint is unchanged; re-run to complete the upload."
            ) from e
    url = f"{constants.ENDPOINT}/{repo_id}"
    logger.info("uploaded %s to %s", folder, url)
    return url


def from_pretrained(repo_id_or_path: str | Path, **kwargs: Any) -> RobodescModel:
    """Load any robodesc model (a Hub repo id or a local folder), whatever its type (``MODELS``).

    Args:
        repo_id_or_path: Hub model id (``namespace/name``) or checkpoint folder.
        **kwargs: Passed to the model class's ``from_pretrained`` (``revision``, ``token``, ...).

    Returns:
        The model in eval mode, with its vocabulary.

    Raises:
        ValueError: If the checkpoint's ``type`` is not a registered model.
    """
    source = str(repo_id_or_path)
    config = read_checkpoint_config(source, kwargs)
    kind = config.get("type") if isinstance(config, dict) else None
    if kind not in MODELS:
        raise ValueError(f"{source} holds a model of unknown type {kind!r}; known: {sorted(MODELS)}.")
    return MODELS[kind][1].from_pretrained(source, **kwargs)


@cli_main(HubPushError)
def main(argv: list[str] | None = None) -> int:
    """CLI: ``python -m robodesc.hub push --checkpoint DIR --repo-id ID [--results JSON] [--private]``."""
    p = argparse.ArgumentParser(prog="python -m robodesc.hub", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    push = sub.add_parser("push", help="upload a checkpoint, its card and results to a Hub model repo")
    push.add_argument("--checkpoint", required=True, help="checkpoint folder or training output_dir")
    push.add_argument("--repo-id", required=True, help="target Hub model repository, namespace/name")
    push.add_argument("--results", default=None, help="results.json of robodesc.evaluate (metrics, figures)")
    push.add_argument("--private", action="store_true", help="create the repository private")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    url = push_model(args.checkpoint, args.repo_id, args.results, private=args.private)
    sys.stdout.write(url + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
