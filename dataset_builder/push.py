"""Publish a recorded robodesc dataset to the Hugging Face Hub. Nothing is ever uploaded unless asked.

    python -m dataset_builder.push data/robodesc --repo-id your-name/robodesc [--private]

Steps: check the target (repo id, a token, not offline), validate the dataset (`dataset_builder.validate`;
any problem refuses the upload), render our dataset card for the target repo, then upload with lerobot's
own `LeRobotDataset.push_to_hub`: create the repo, upload the folder (`images/` left out), push the card,
and tag the result `v3.0` (the tag loaders resolve).

The card: lerobot's `push_to_hub` pushes a card built by `create_lerobot_dataset_card` from its generic
template, after the folder upload and before the tag. While our upload runs, that function is swapped for
one returning our card (`cards.dataset_card`, rendered from the dataset with the target repo id), so the
commit tagged `v3.0` carries our README and the tag stays lerobot's. The local folder is only read: the
card is rendered in memory, and the local README.md (which has a `root=` loading hint) is uploaded with the
folder and then replaced on the Hub by the card commit.

A failure (no token, offline mode, network error, HTTP error) raises `PushError` naming the repo, the step
and the cause; the local dataset is untouched. The CLI exits 2 when the upload was refused before any
request and 1 when it failed on the way (the repo may then hold a partial upload; re-run to complete it).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from collections.abc import Iterator
from pathlib import Path

from dataset_builder.cli import cli_main

logger = logging.getLogger(__name__)

# URL fragment of a Hub API call -> the step of the upload it belongs to (for error messages)
_STEPS = {
    "/api/repos/create": "creating the repository",
    "/preupload/": "preparing the file upload",
    "/commit/": "committing files",
    "/tag/": "tagging the dataset version",
    "/api/validate-yaml": "validating the dataset card",
    "/refs": "listing the repository's refs",
}


class PushError(RuntimeError):
    """The dataset was not (fully) uploaded; the message names the repo, the step and the cause.

    Attributes:
        refused: True when nothing was sent to the Hub (bad input, no token, invalid dataset).
    """

    def __init__(self, message: str, refused: bool = False):
        super().__init__(message)
        self.refused = refused

    @property
    def exit_code(self) -> int:
        """The CLI's exit code: 2 refused before any request, 1 failed on the way."""
        return 2 if self.refused else 1


def upload_problem(repo_id: str) -> str | None:
    """Why an upload to the Hub repo `repo_id` (dataset or model) cannot start; None when it can.

    Checked without any request: the repo id's form, huggingface_hub's offline mode, a token.
    """
    from huggingface_hub import constants, get_token
    from huggingface_hub.errors import HFValidationError
    from huggingface_hub.utils import validate_repo_id

    try:
        validate_repo_id(repo_id)
    except HFValidationError as e:
        return f"invalid repo id {repo_id!r}: {e}"
    if "/" not in repo_id or repo_id.startswith("local/"):
        return (
            f"repo id {repo_id!r} must be 'namespace/name' with your user or organization name as namespace"
        )
    if constants.HF_HUB_OFFLINE:
        return f"cannot upload to {repo_id}: HF_HUB_OFFLINE is set; unset it to upload"
    if get_token() is None:
        return f"cannot upload to {repo_id}: no Hugging Face token; set HF_TOKEN or run `hf auth login`"
    return None


def check_push_target(repo_id: str) -> None:
    """Checks, without any request, that an upload to the dataset repo `repo_id` can start.

    Raises:
        PushError: The repo id is malformed, no token is available, or huggingface_hub is in offline mode.
    """
    problem = upload_problem(repo_id)
    if problem is not None:
        raise PushError(problem, refused=True)


def hub_card(root: Path, repo_id: str):
    """Our dataset card (`cards.dataset_card`) rendered for the Hub repo `repo_id` (no local `root=` hint).

    Returns:
        A huggingface_hub `DatasetCard`.
    """
    from importlib import resources

    from huggingface_hub import DatasetCard

    from cards.dataset_card import card_fields, render_dataset_card

    card = render_dataset_card(root)
    fields = card_fields(root) | {"repo_id": repo_id, "local": False}
    template = resources.files("cards") / "templates" / "dataset_card.md"  # the one render_dataset_card uses
    return DatasetCard.from_template(card.data, template_str=template.read_text(), **fields)


@contextlib.contextmanager
def _offline() -> Iterator[None]:
    """huggingface_hub offline mode for a block: reading the local dataset must never download into it.

    `LeRobotDataset(repo_id, root=...)` fetches from the Hub repo `repo_id` into `root` whatever it cannot
    load locally; with the target repo already on the Hub, an incomplete local folder would be "repaired".
    """
    from huggingface_hub import constants

    before = constants.HF_HUB_OFFLINE
    constants.HF_HUB_OFFLINE = True
    try:
        yield
    finally:
        constants.HF_HUB_OFFLINE = before


@contextlib.contextmanager
def _lerobot_pushes_card(card) -> Iterator[None]:
    """Makes `LeRobotDataset.push_to_hub` push `card` instead of the one it builds itself (see module doc)."""
    import lerobot.datasets.lerobot_dataset as lerobot_dataset

    if not hasattr(lerobot_dataset, "create_lerobot_dataset_card"):
        raise PushError(
            "this lerobot version builds its card differently; dataset_builder.push needs lerobot 0.6.1"
        )
    original = lerobot_dataset.create_lerobot_dataset_card
    lerobot_dataset.create_lerobot_dataset_card = lambda *args, **kwargs: card
    try:
        yield
    finally:
        lerobot_dataset.create_lerobot_dataset_card = original


def what_failed(e: BaseException, steps: dict[str, str] = _STEPS) -> str:
    """The failed step and its cause, e.g. 'committing files (POST .../commit/main answered 500: ...)'.

    Args:
        e: The exception a huggingface_hub call raised.
        steps: URL fragment of a Hub API call -> the step it belongs to.
    """
    import httpx

    response = getattr(e, "response", None)
    request = None
    with contextlib.suppress(
        RuntimeError, AttributeError
    ):  # httpx raises RuntimeError when no request is set
        request = response.request if isinstance(response, httpx.Response) else e.request  # type: ignore
    if request is None:
        return f"{type(e).__name__}: {e}"
    url = str(request.url)
    step = next((s for frag, s in steps.items() if frag in url), "a Hub request")
    if isinstance(response, httpx.Response):
        detail = getattr(e, "server_message", None) or response.reason_phrase
        return f"{step} ({request.method} {url} answered {response.status_code}: {detail})"
    return f"{step} ({request.method} {url}: {type(e).__name__}: {e})"


def push_dataset(root: str | Path, repo_id: str, private: bool = False, decode_video: bool = True) -> str:
    """Validates the dataset at `root` and uploads it, with our card, to the Hub dataset repo `repo_id`.

    Args:
        root: The dataset folder (a robodesc LeRobotDataset); it is only read.
        repo_id: Target dataset repository, `namespace/name`; created if missing.
        private: Create the repository private (an existing repo keeps its visibility).
        decode_video: Let validation decode each episode's first and last video frames.

    Returns:
        The URL of the dataset repository.

    Raises:
        PushError: Refused (bad target, no token, invalid dataset; nothing was sent) or failed on the way.
    """
    import httpx
    from huggingface_hub import constants
    from lerobot.datasets import LeRobotDataset

    from dataset_builder.validate import DatasetError, validate

    root = Path(root)
    check_push_target(repo_id)
    with _offline():  # validation and the local open only read `root`
        try:
            report = validate(root, repo_id, decode_video=decode_video)
        except DatasetError as e:
            raise PushError(f"not uploading to {repo_id}: {e}", refused=True) from None
        if not report.ok:
            raise PushError(
                f"not uploading {root} to {repo_id}: validation failed\n{report.text()}", refused=True
            )
        card = hub_card(root, repo_id)
        ds = LeRobotDataset(repo_id, root=root, video_backend="pyav")
    logger.info(
        "uploading %s (%d episodes) to dataset repo %s on %s",
        root,
        ds.num_episodes,
        repo_id,
        constants.ENDPOINT,
    )
    try:
        with _lerobot_pushes_card(card):
            ds.push_to_hub(private=private, tag_version=True, push_videos=True)
    except (httpx.HTTPError, OSError, ValueError) as e:  # HfHubHTTPError is both; ValueError: card rejected
        raise PushError(
            f"upload of {root} to dataset repo {repo_id} on {constants.ENDPOINT} failed while "
            f"{what_failed(e)}. "
            "The local dataset is unchanged; the Hub repo may hold a partial upload: re-run to complete it."
        ) from e
    url = f"{constants.ENDPOINT}/datasets/{repo_id}"
    logger.info("uploaded %s to %s (tag %s)", root, url, ds.meta.info["codebase_version"])
    return url


@cli_main(PushError)
def main(argv: list[str] | None = None) -> int:
    """CLI: `python -m dataset_builder.push ROOT --repo-id ID [--private] [--no-video]`."""
    p = argparse.ArgumentParser(prog="python -m dataset_builder.push", description=__doc__.splitlines()[0])
    p.add_argument("root", help="the dataset folder")
    p.add_argument("--repo-id", required=True, help="target Hub dataset repository, namespace/name")
    p.add_argument("--private", action="store_true", help="create the repository private")
    p.add_argument("--no-video", action="store_true", help="validation skips decoding first/last frames")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    url = push_dataset(args.root, args.repo_id, private=args.private, decode_video=not args.no_video)
    print(url)  # noqa: T201
    return 0


if __name__ == "__main__":
    sys.exit(main())
