"""What the model's own tag answers would score: the thesis' "all" metric if each caption named them.

    python bench/head_all.py CHECKPOINT --test ROOT

Each test episode counts as right when the model's own tag answers (``RobodescModel.predict_tags``: the
captioner's tag heads, and its trace probes where they answer) name every tag of its task correctly: the
"all" metric a sentence rendered from them would get. Prints the per-key accuracy, then
`head_all=<percent>` and the same per task. Beside the model's own "all" (evaluate's results.json) it tells
whether the errors are in what the encoders know or in what the decoder writes.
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
    from robodesc.evaluate import eval_dataset, load_checkpoint
    from robodesc.metrics import predicted_tag_accuracy, predicted_tag_all
    from robodesc.predict import predict_tags

    torch.set_num_threads(args.threads)
    model, train_config = load_checkpoint(args.checkpoint)
    ds = eval_dataset(model, train_config, DatasetConfig(root=args.test), None, progress=False)
    predicted = predict_tags(model, ds)
    if predicted is None:
        raise SystemExit(f"{args.checkpoint} gives no tag answers (no tag heads).")
    truth = [ds.index.tags[i] for i, _ in ds.samples]
    print(json.dumps({k: round(v, 2) for k, v in predicted_tag_accuracy(predicted, truth).items()}))
    overall, per_task = predicted_tag_all(predicted, truth)
    print(f"per_task={json.dumps({t: round(v, 2) for t, v in per_task.items()})}")
    print(f"head_all={overall:.2f}")


if __name__ == "__main__":
    main()
