"""The leakage guard and the training-condition guard: honest numbers are enforced, not promised."""

import json

import pytest

from robodesc.data import DatasetConfig, EpisodeIndex
from robodesc.provenance import (
    TRAINING_DATA_FILE,
    LeakageError,
    _ranges,
    check_no_leakage,
    check_trainable,
    overlap,
    read_training_data,
)


def test_seed_ranges_and_overlap():
    info = {"seed_ranges": _ranges([5, 1, 2, 3, 10, 11, 1_000_000])}
    assert info["seed_ranges"] == [[1, 3], [5, 5], [10, 11], [1_000_000, 1_000_000]]
    assert overlap(info, [0, 2, 4, 5, 9, 11, 12, 1_000_000]) == [2, 5, 11, 1_000_000]
    assert overlap(info, [4, 6, 12, 20_000_000]) == []


def test_checkpoint_refuses_its_own_training_data_and_accepts_a_disjoint_split(trained_checkpoint, recorded):
    info = read_training_data(trained_checkpoint)
    train = EpisodeIndex.load(DatasetConfig(root=str(recorded.train)))
    assert info["n_episodes"] == len(train) and info["split"] == "train" and info["condition"] == "standard"
    assert sorted(train.seeds) == [s for a, b in info["seed_ranges"] for s in range(a, b + 1)]
    with pytest.raises(LeakageError, match=str(recorded.train)):
        check_no_leakage(trained_checkpoint, train)
    check_no_leakage(trained_checkpoint, EpisodeIndex.load(DatasetConfig(root=str(recorded.test))))


def test_evaluate_names_both_datasets_and_exits_2(trained_checkpoint, recorded, tmp_path, capsys, caplog):
    from robodesc.evaluate import main

    out = tmp_path / "eval"
    args = [f"--checkpoint={trained_checkpoint}", f"--dataset.root={recorded.train}", f"--output_dir={out}"]
    code = main([*args, "--caption_metrics=false", "--figures=false"])
    assert code == 2
    err = capsys.readouterr().err + caplog.text
    assert (
        "shares" in err and str(recorded.train) in err and not (tmp_path / "eval" / "results.json").exists()
    )
    assert (trained_checkpoint / TRAINING_DATA_FILE).is_file()


def test_training_refuses_a_generalization_set(dataset_copy, tiny_config, tmp_path):
    from robodesc.train import train

    root = dataset_copy("train")
    meta = root / "meta" / "robodesc.json"
    prov = json.loads(meta.read_text())
    prov["record_config"]["condition"] = "lighting"
    meta.write_text(json.dumps(prov))
    with pytest.raises(ValueError, match="generalization set"):
        check_trainable(EpisodeIndex.load(DatasetConfig(root=str(root))))
    with pytest.raises(ValueError, match="lighting"):
        train(tiny_config(tmp_path / "run", dataset=DatasetConfig(root=str(root))))


def test_training_refuses_validation_data_that_shares_its_seeds(recorded, tiny_config, tmp_path):
    from robodesc.train import train

    with pytest.raises(LeakageError, match="--split val"):
        train(tiny_config(tmp_path / "run", val_dataset=DatasetConfig(root=str(recorded.train))))


def test_held_out_pairs_leave_training_and_are_all_an_evaluation_reads(recorded, tiny_config, tmp_path):
    from robodesc.evaluate import EvalConfig, evaluate
    from robodesc.train import train

    index = EpisodeIndex.load(DatasetConfig(root=str(recorded.train)))
    task, obj = index.held_pairs()[0]
    pair = f"{task}:{obj}"
    n_pair = index.held_pairs().count((task, obj))
    result = train(tiny_config(tmp_path / "run", hold_out=[pair], eval_every=0, steps=2, save_every=2))
    assert read_training_data(result.checkpoint)["n_episodes"] == len(index) - n_pair
    test = EpisodeIndex.load(DatasetConfig(root=str(recorded.test)))
    pairs = sorted(set(test.held_pairs()))
    chosen = f"{pairs[0][0]}:{pairs[0][1]}"
    cfg = EvalConfig(
        checkpoint=str(result.checkpoint),
        dataset=DatasetConfig(root=str(recorded.test)),
        output_dir=str(tmp_path / "eval"),
        pairs=[chosen],
        caption_metrics=False,
        figures=False,
        progress=False,
    )
    results = evaluate(cfg)
    assert results["n_episodes"] == test.held_pairs().count(pairs[0])
    with pytest.raises(ValueError, match="task:object"):
        EvalConfig(checkpoint="x", dataset=DatasetConfig(root="y"), pairs=["exchange:lid"])
