"""Recording conditions: which (task, object) pairs each one draws, and that a recording says which it is."""

import json

import pytest

from dataset_builder import features as F
from dataset_builder.conditions import COGENT_ACTION, CONDITIONS, draw_perturbation
from dataset_builder.language.schema import GraspObject, Task
from dataset_builder.record import RecordConfig, RecordError


def test_cogent_action_records_only_the_held_out_pairs():
    cfg = RecordConfig(condition="cogent_action", episodes=4)
    assert cfg.task_list() == [Task.EXCHANGE, Task.POUR]
    choices = cfg.choices()
    assert choices.for_task(Task.EXCHANGE).objects == (GraspObject.GLASS,)
    assert choices.for_task(Task.POUR).objects == (GraspObject.JAR,)


@pytest.mark.parametrize("condition", [c for c in CONDITIONS if c != "cogent_action"])
def test_every_other_condition_never_draws_the_held_out_pairs(condition):
    import numpy as np

    choices = RecordConfig(condition=condition, episodes=4).choices()
    for task, obj in COGENT_ACTION:
        allowed = choices.for_task(task).objects
        assert obj not in allowed and len(allowed) == len(GraspObject) - 1
        rng = np.random.default_rng(0)
        assert obj not in {choices.for_task(task).pick_object(rng) for _ in range(200)}
    assert choices.for_task(Task.PICK).objects == tuple(GraspObject)  # only the pairs are held out


def test_cogent_action_needs_one_of_its_tasks():
    with pytest.raises(RecordError, match="cogent_action"):
        RecordConfig(condition="cogent_action", tasks="pick,twist")


def test_unknown_condition_names_the_valid_ones():
    with pytest.raises(RecordError, match="motion_variation"):
        RecordConfig(condition="fog")


def test_perturbations_come_from_their_own_generator():
    assert draw_perturbation("standard", 5) == draw_perturbation("cogent_action", 5).__class__()
    for condition in ("lighting", "object_variation", "motion_variation"):
        assert draw_perturbation(condition, 5) == draw_perturbation(condition, 5)
        assert draw_perturbation(condition, 5).condition == condition
    yaws = [draw_perturbation("motion_variation", s).yaw for s in range(40)]
    assert min(yaws) < 0 < max(yaws)
    assert len({draw_perturbation("object_variation", s).variant for s in range(40)}) >= 3


def test_shards_forward_the_condition(tmp_path):
    from dataset_builder.distributed import RecordShard

    cfg = RecordConfig(condition="lighting", episodes=30, shard_size=10, root=str(tmp_path / "ds"))
    step = RecordShard(vars(cfg) | {"root": str(tmp_path / "ds")})
    assert {step.shard_config(r).condition for r in range(3)} == {"lighting"}


@pytest.mark.sim
def test_record_writes_the_condition_to_provenance_and_card(tmp_path):
    from huggingface_hub import DatasetCard

    from dataset_builder.record import main

    root = tmp_path / "mv"
    args = ["--condition=motion_variation", "--split=test", "--tasks=pick", "--episodes=1", "--fps=10"]
    assert main([*args, "--camera_size=32", f"--root={root}"]) == 0
    prov = json.loads((root / "meta" / F.PROVENANCE_FILE).read_text())
    assert prov["record_config"]["condition"] == "motion_variation"
    assert prov["condition"]["name"] == "motion_variation" and prov["condition"]["motion_yaw_deg"] == [10, 40]
    card = DatasetCard.load(root / "README.md").text
    assert "`motion_variation`" in card and "turned 10-40 degrees" in card
    # the same root under another condition is another dataset: refused, nothing changed
    with pytest.raises(RecordError, match="condition"):
        from dataset_builder.record import record

        record(RecordConfig(condition="lighting", split="test", tasks="pick", episodes=1, fps=10,
                            camera_size=32, root=str(root)), progress=False)  # fmt: skip


def test_a_provenance_without_condition_is_a_standard_one():
    from dataset_builder.provenance import comparable_settings

    cfg = RecordConfig(episodes=3)
    old = {k: v for k, v in vars(cfg).items() if k != "condition"}
    assert comparable_settings(old) == comparable_settings(vars(cfg))
    assert comparable_settings(old) != comparable_settings(
        vars(RecordConfig(episodes=3, condition="lighting"))
    )
