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

    from robodesc.data.episodes import DatasetConfig
    from robodesc.evaluate import eval_dataset, load_checkpoint, predict_head_tags
    from robodesc.models.tag_head import head_accuracy, head_all

    torch.set_num_threads(args.threads)
    model, train_config = load_checkpoint(args.checkpoint)
    ds = eval_dataset(model, train_config, DatasetConfig(root=args.test), None, progress=False)
    predicted = predict_head_tags(model, ds)
    if predicted is None:
        raise SystemExit(f"{args.checkpoint} has no tag heads (model.tag_head off or no tag classes).")
    truth = [ds.index.tags[i] for i, _ in ds.samples]
    print(json.dumps({k: round(v, 2) for k, v in head_accuracy(predicted, truth).items()}))
    overall, per_task = head_all(predicted, truth)
    print(f"per_task={json.dumps({t: round(v, 2) for t, v in per_task.items()})}")
    print(f"head_all={overall:.2f}")


if __name__ == "__main__":
    main()
