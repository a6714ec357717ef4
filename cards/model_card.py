"""The model card, rendered from a checkpoint folder and the ``results.json`` of its evaluation.

    python -m cards.model_card outputs/study/rows/ours_both/train/checkpoints/last \
        --results outputs/study/rows/ours_both/eval/results.json [--repo-id you/robodesc-captioner] \
        [--out README.md]

The card states the architecture (from ``config.json``), the training data and run (``train_config.json``,
with a link to the dataset card), the tag and caption metrics as Hugging Face ``model-index`` YAML front
matter (from ``results.json``, never retyped), the evaluation figures, limitations, license and citations.
The template (``cards/templates/model_card.md``) is package data rendered with huggingface_hub's
``ModelCard.from_template``, as the dataset card is.
"""

from __future__ import annotations

import argparse
import json
import sys
from importlib import resources
from pathlib import Path

from robodesc.metrics import METRIC_NAMES, TAG_METRIC_NAMES

LICENSE = "apache-2.0"
# Where the card expects the figures, relative to the card (the Hub push uploads them there).
FIGURES_DIR = "figures"
ARCHITECTURES = {
    "captioner": (
        "The thesis captioner (Kalirathinam 2021, chapter 3): start/end image region features → dense+ReLU; "
        "joint trace → dense+ReLU → GRU; additive attention from the decoder state to the image regions and "
        "to the joint steps, additive self-attention over the two context vectors; a GRU decoder started "
        "from the joint GRU's last state; teacher forcing, beam search. Our additions, each a config field "
        "below (all off in the thesis preset): a linear summary and the max-pool of the joint trace "
        "(`trace_summary`, `joint_max_pool`); all image regions of a training example zeroed at random "
        "(`image_dropout`); and grounding (`grounded`): forward kinematics of the joint trace say where "
        "each gripper was in the image, so the first grasp gives a crop of the start frame showing the "
        "held object and the largest turn one showing the bowl; one role head per role (held object and "
        "colour, bowl and colour, agent, receiver, direction, quantity, action), shared by every task, "
        "reads those crops (white-balanced against the table, re-lit at random in training: `relight`), "
        "the trace and the events' geometry; the decoder writes the sentence with its value slots open "
        "and they are filled with the heads' answers among the values the schema admits for the task."
    ),
    "m2t": (
        "Meshed-Memory Transformer baseline (Cornia et al., CVPR 2020), re-implemented on "
        "`scaled_dot_product_attention`: a memory-augmented encoder (learned memory slots in every "
        "self-attention) over the image region features (and, for `modality=both`, the projected joint steps "
        "as extra tokens), and a meshed decoder whose gated cross-attention reads every encoder layer; "
        "cross-entropy training, beam search."
    ),
}


def _read_json(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}


def dataset_link(train_config: dict) -> tuple[str, str]:
    """(name, link) of the training dataset's card: its Hub page, else the local card README.md."""
    dataset = train_config.get("dataset") or {}
    repo_id, root = dataset.get("repo_id"), dataset.get("root")
    if not repo_id and root:
        provenance = _read_json(Path(root) / "meta" / "robodesc.json")
        repo_id = provenance.get("record_config", {}).get("repo_id")
    if repo_id and not repo_id.startswith("local/"):
        return repo_id, f"https://huggingface.co/datasets/{repo_id}"
    if root:
        return repo_id or Path(root).name, str(Path(root) / "README.md")
    return repo_id or "unknown", ""


def card_fields(checkpoint: Path, results: dict, repo_id: str | None = None) -> dict:
    """The template's fields, read from the checkpoint folder and its evaluation results."""
    from robodesc.evaluate import load_checkpoint

    checkpoint = Path(checkpoint)
    model, train_config = load_checkpoint(checkpoint)
    config = _read_json(checkpoint / "config.json")
    kind = config["type"]
    name, link = dataset_link(train_config)
    figures = {
        key: f"{FIGURES_DIR}/{Path(path).name}"
        for key, path in sorted((results.get("figures") or {}).items())
    }
    model_name = repo_id.split("/")[-1] if repo_id else f"robodesc-{kind}-{config.get('modality', '')}"
    return {
        "model_name": model_name,
        "repo_id": repo_id,
        "kind": kind,
        "architecture": ARCHITECTURES.get(kind, kind),
        "config": {k: v for k, v in config.items() if k not in ("type", "robodesc_format")},
        "n_parameters": model.num_parameters(),
        "vocab_size": len(model.vocab),
        "dataset_name": name,
        "dataset_link": link,
        "train": {
            k: train_config.get(k) for k in ("steps", "epochs", "batch_size", "lr", "seed", "captions")
        },
        "eval_dataset": results.get("dataset", ""),
        "n_episodes": results.get("n_episodes"),
        "strategy": results.get("strategy"),
        "beam_size": results.get("beam_size"),
        "decided_by": decided_by(results),
        "tag_metrics": {TAG_METRIC_NAMES[k]: results.get(k) for k in TAG_METRIC_NAMES},
        "caption_metrics": {v: results[k] for k, v in METRIC_NAMES.items() if k in results},
        "figures": figures,
        "license": LICENSE,
    }


def decided_by(results: dict) -> str:
    """What filled the sentence's value slots in this evaluation, in words ("" if the decoder wrote them)."""
    if (results.get("decoding") or {}).get("open_slots"):
        return "the value slots were filled by the role heads' answers"
    return ""


def eval_results(results: dict, dataset_name: str) -> list:
    """``model-index`` entries: every tag metric (percent) and caption metric present in ``results``."""
    from huggingface_hub import EvalResult

    common = {
        "task_type": "image-to-text",
        "task_name": "Robot behaviour description",
        "dataset_type": dataset_name,
        "dataset_name": results.get("dataset", dataset_name),
        "dataset_split": "test",
    }
    out = []
    for key, label in TAG_METRIC_NAMES.items():
        if results.get(key) is not None:  # e.g. quantity without a Pour episode: not measured
            out.append(
                EvalResult(
                    metric_type=f"tag_{key}", metric_name=f"{label} (%)", metric_value=results[key], **common
                )
            )
    for key, label in METRIC_NAMES.items():
        if key in results:
            out.append(EvalResult(metric_type=key, metric_name=label, metric_value=results[key], **common))
    return out


def render_model_card(checkpoint: str | Path, results: dict, repo_id: str | None = None):
    """The card of ``checkpoint`` with the metrics of ``results`` as a huggingface_hub ``ModelCard``."""
    from huggingface_hub import ModelCard, ModelCardData

    fields = card_fields(Path(checkpoint), results, repo_id)
    datasets = [fields["dataset_name"]] if fields["dataset_link"].startswith("https://") else None
    data = ModelCardData(
        model_name=fields["model_name"],
        license=LICENSE,
        library_name="robodesc",
        language="en",
        datasets=datasets,
        tags=["robodesc", "robotics", "captioning", "LeRobot", fields["kind"]],
        pipeline_tag="image-to-text",
        eval_results=eval_results(results, fields["dataset_name"]) or None,
    )
    template = resources.files("cards") / "templates" / "model_card.md"
    return ModelCard.from_template(data, template_str=template.read_text(encoding="utf-8"), **fields)


def write_model_card(
    checkpoint: str | Path,
    results_path: str | Path,
    out: str | Path | None = None,
    repo_id: str | None = None,
) -> Path:
    """Render and write the card (default ``<checkpoint>/README.md``); returns its path."""
    results = json.loads(Path(results_path).read_text(encoding="utf-8"))
    path = Path(out) if out is not None else Path(checkpoint) / "README.md"
    render_model_card(checkpoint, results, repo_id).save(path)
    return path


def main(argv: list[str] | None = None) -> int:
    """CLI: ``python -m cards.model_card CHECKPOINT --results RESULTS_JSON [--repo-id ID] [--out PATH]``."""
    p = argparse.ArgumentParser(prog="python -m cards.model_card", description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", help="checkpoint folder (config.json, model.safetensors, tokenizer.json)")
    p.add_argument("--results", required=True, help="results.json of robodesc.evaluate")
    p.add_argument("--repo-id", default=None, help="the Hub model repo the card is for")
    p.add_argument("--out", default=None, help="where to write the card (default CHECKPOINT/README.md)")
    args = p.parse_args(argv)
    try:
        path = write_model_card(args.checkpoint, args.results, args.out, args.repo_id)
    except (OSError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)  # noqa: T201
        return 2
    print(path)  # noqa: T201
    return 0


if __name__ == "__main__":
    sys.exit(main())
