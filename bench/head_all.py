"""What the tag heads alone would score: the thesis' "all" metric if each caption named the heads' tags.

    python bench/head_all.py CHECKPOINT --test ROOT

Each test episode counts as right when the captioner's auxiliary tag heads (``robodesc.models.tag_head``)
name every tag of its task correctly: the "all" metric a sentence rendered from their predictions would get.
Prints the per-key head accuracy, then `head_all=<percent>` and the same per task. Beside the model's own
"all" (evaluate's results.json) it tells whether the errors are in what the encoders know (the heads) or in
what the decoder writes.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("HF_HUB_OFFLINE", "1")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", help="robodesc checkpoint (folder, training output folder or Hub id)")
    p.add_argument("--test", required=True, help="test dataset root")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()

    import torch
    from torch.utils.data import DataLoader

    from robodesc.data.dataset import collate, to_device
    from robodesc.data.episodes import DatasetConfig
    from robodesc.evaluate import eval_dataset, load_checkpoint
    from robodesc.models.tag_head import SKIPPED_KEYS, head_accuracy

    torch.set_num_threads(args.threads)
    model, train_config = load_checkpoint(args.checkpoint)
    if not getattr(model.config, "uses_tag_head", False):
        raise SystemExit(f"{args.checkpoint} has no tag heads (model.tag_head off or no tag classes).")
    ds = eval_dataset(model, train_config, DatasetConfig(root=args.test), None, progress=False)
    predicted = []
    with torch.no_grad():
        for batch in DataLoader(ds, batch_size=64, collate_fn=collate):
            predicted += model.predict_tags(to_device(batch, "cpu"))
    truth = [json.loads(ds.index.tags[i]) for i, _ in ds.samples]
    print(json.dumps({k: round(v, 2) for k, v in head_accuracy(predicted, truth).items()}))
    right: dict[str, list[bool]] = {}
    for pred, tags in zip(predicted, truth, strict=True):
        ok = all(pred.get(k) == str(v) for k, v in tags.items() if k not in SKIPPED_KEYS)
        right.setdefault(tags.get("task", "-"), []).append(ok)
    n = sum(len(v) for v in right.values())
    per_task = {t: round(100.0 * sum(v) / len(v), 2) for t, v in sorted(right.items())}
    print(f"per_task={json.dumps(per_task)}")
    print(f"head_all={100.0 * sum(sum(v) for v in right.values()) / n:.2f}")


if __name__ == "__main__":
    main()
