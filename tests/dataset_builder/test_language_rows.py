"""A recording's language rows: lerobot reads, validates and renders them; they regenerate from the seed."""

import json
import shutil

import pytest

from dataset_builder import features as F
from dataset_builder.language_rows import SIDECAR, read_language, write_language_rows

pytestmark = pytest.mark.sim
STYLES = ("task_aug", "plan", "subtask", "memory", "motion")


def _load(root):
    from lerobot.datasets import LeRobotDataset

    return LeRobotDataset("local/robodesc", root=root, video_backend="pyav")


def _frames(ds, e):
    ep = ds.meta.episodes[e]
    return range(int(ep["dataset_from_index"]), int(ep["dataset_to_index"]))


def _t(row) -> float:
    return float(row["timestamp"])


def test_every_episode_has_every_style_and_lerobots_validator_passes(pick_exchange_recording):
    from dataset_builder.language_check import check_lerobot, episode_rows
    from dataset_builder.validate import validate

    _, root, _ = pick_exchange_recording
    ds = _load(root)
    from lerobot.annotations.steerable_pipeline.validator import classify_vqa_answer

    asked = set()
    for e in range(ds.meta.total_episodes):
        rows = ds[_frames(ds, e)[0]][F.LANGUAGE_PERSISTENT]
        counts = {s: sum(r["style"] == s for r in rows) for s in STYLES}
        assert counts["task_aug"] == 4 and counts["plan"] == 1 and counts["subtask"] >= 5, counts
        assert counts["motion"] == counts["subtask"] and counts["memory"] == counts["subtask"] - 1
        events = [r for i in _frames(ds, e) for r in ds[i][F.LANGUAGE_EVENTS]]
        assert {r["style"] for r in events} == {"vqa"} and all(r["camera"] == F.OBS_IMAGE for r in events)
        kinds = [classify_vqa_answer(json.loads(r["content"])) for r in events if r["role"] == "assistant"]
        assert {"bbox", "keypoint", "attribute", "spatial"} <= set(kinds) and kinds.count("bbox") == 2
        asked |= set(kinds)
    assert asked == {"bbox", "keypoint", "count", "attribute", "spatial"}
    problems = []
    check_lerobot(episode_rows(root), lambda e, m: problems.append((e, m)))
    assert problems == []
    report = validate(root)
    assert report.ok, report.text()


def test_active_at_a_frame_inside_step_k_returns_step_k(pick_exchange_recording):
    from lerobot.datasets.language_render import active_at

    _, root, _ = pick_exchange_recording
    ds = _load(root)
    for e in range(ds.meta.total_episodes):
        frames = _frames(ds, e)
        rows = ds[frames[0]][F.LANGUAGE_PERSISTENT]
        steps = sorted((r for r in rows if r["style"] == "subtask"), key=_t)
        starts = [_t(r) for r in steps]
        for i in frames:
            t = float(ds[i]["timestamp"])
            k = max(j for j, s in enumerate(starts) if s <= t)  # the step whose span holds the frame
            assert active_at(t, persistent=rows, style="subtask")["content"] == steps[k]["content"]
            memory = active_at(t, persistent=rows, style="memory")
            assert (memory is None) == (k == 0)
            assert active_at(t, persistent=rows, style="motion")["timestamp"] == steps[k]["timestamp"]


def test_a_lerobot_recipe_renders_the_rows_per_frame(pick_exchange_recording):
    from lerobot.configs.recipe import MessageTurn, TrainingRecipe
    from lerobot.datasets.language_render import active_at, render_sample
    from lerobot.lerobot_types import TransitionKey
    from lerobot.processor.render_messages_processor import RenderMessagesStep

    _, root, _ = pick_exchange_recording
    ds = _load(root)
    steer = TrainingRecipe(
        messages=[
            MessageTurn(role="user", content="${task}\n${plan}", stream="high_level"),
            MessageTurn(role="assistant", content="${memory}", stream="high_level", if_present="memory"),
            MessageTurn(role="assistant", content="${subtask}", stream="high_level", target=True),
        ]
    )
    vqa = TrainingRecipe(
        messages=[
            MessageTurn(role="user", content="${vqa_query}", stream="high_level", if_present="vqa_query"),
            MessageTurn(
                role="assistant", content="${vqa}", stream="high_level", target=True, if_present="vqa"
            ),
        ]
    )
    answered = 0
    for i in _frames(ds, 1):
        item = ds[i]
        rows, events, t = item[F.LANGUAGE_PERSISTENT], item[F.LANGUAGE_EVENTS], float(item["timestamp"])
        out = render_sample(recipe=steer, persistent=rows, events=events, t=t, sample_idx=i)
        paraphrases = [r["content"] for r in rows if r["style"] == "task_aug"]
        assert (
            out["messages"][0]["content"].split("\n")[0] in paraphrases
        )  # ${task} rotates the task_aug rows
        assert out["messages"][-1]["content"] == active_at(t, persistent=rows, style="subtask")["content"]
        asked = render_sample(recipe=vqa, persistent=rows, events=events, t=t, sample_idx=i)
        assert (asked is None) == (not events)
        if asked is not None:
            answered += 1
            assert json.loads(asked["messages"][-1]["content"])  # an answer in one of lerobot's shapes
        step = RenderMessagesStep(recipe=steer)
        done = step({TransitionKey.COMPLEMENTARY_DATA: {**item, "task": None}})
        assert done[TransitionKey.COMPLEMENTARY_DATA]["messages"] == out["messages"]
    assert answered >= 5


def test_a_recorded_episode_regenerates_its_rows_from_its_seed(pick_exchange_recording):
    from dataset_builder.episode import WorldPool, run_episode
    from dataset_builder.language_rows import episode_language

    cfg, root, _ = pick_exchange_recording
    ds = _load(root)
    prov = json.loads((root / "meta" / F.PROVENANCE_FILE).read_text())
    lines = read_language(root)
    worlds = WorldPool()
    try:
        for e in (0, 1):  # a pick and an exchange
            first = ds[_frames(ds, e)[0]]
            tags, seed = json.loads(first[F.TAGS]), int(first[F.SEED])
            world = worlds.get(tags["task"])
            every = prov["scene"]["record_every"]
            ep = run_episode(world, tags["task"], seed, cfg.choices(), record_every=every)
            again = episode_language(world, ep, cfg.fps)
            assert again == lines[seed]
            stored = [r for r in first[F.LANGUAGE_PERSISTENT] if r["style"] != "task_aug"]

            def key(r):
                return _t(r), r["style"]  # the order lerobot's writer stores them in

            assert [(r["style"], r["content"]) for r in sorted(again["persistent"], key=key)] == [
                (r["style"], r["content"]) for r in stored
            ]
    finally:
        worlds.close()


def _tampered(root, tmp_path, change):
    copy = tmp_path / "ds"
    shutil.copytree(root, copy)
    lines = read_language(copy)
    for line in lines.values():
        change(line)
    (copy / "meta" / SIDECAR).write_text("".join(json.dumps(line) + "\n" for line in lines.values()))
    write_language_rows(copy)
    from dataset_builder.validate import validate

    return validate(copy, decode_video=False).text()


def _vqa_answers(line, key):
    return [r for r in line["events"] if r["role"] == "assistant" and key in json.loads(r["content"])]


def test_validate_names_bad_boxes_steps_and_vqa(pick_exchange_recording, tmp_path):
    _, root, _ = pick_exchange_recording

    def box_outside(line):
        row = _vqa_answers(line, "detections")[0]
        answer = json.loads(row["content"])
        answer["detections"][0]["bbox"] = [120, 2, 140, 9]
        row["content"] = json.dumps(answer)

    text = _tampered(root, tmp_path / "a", box_outside)
    assert "is not inside the 128x128 frame" in text and "does not hold its projected centre" in text

    def swap_steps(line):
        subtasks = [r for r in line["persistent"] if r["style"] == "subtask"]
        subtasks[1]["content"], subtasks[2]["content"] = subtasks[2]["content"], subtasks[1]["content"]

    text = _tampered(root, tmp_path / "b", swap_steps)
    assert "read as {'task': 'missing'" in text and "do not list the" in text

    def bad_time_and_shape(line):
        next(r for r in line["persistent"] if r["style"] == "subtask")["timestamp"] = 0.05
        _vqa_answers(line, "label")[0]["content"] = json.dumps({"colour": "red"})
        line["centres"] = {}

    text = _tampered(root, tmp_path / "c", bad_time_and_shape)
    assert "not at the first frame" in text and "are not frames of the episode" in text
    assert "StagingValidator" in text and "does not match any known shape" in text
    assert "no recorded centre" in text


def test_the_card_lists_the_styles_and_shows_a_frame_with_its_boxes(pick_exchange_recording):
    import numpy as np
    from PIL import Image

    from cards.language_summary import EXAMPLE, SCALE, language_rows, style_counts

    _, root, _ = pick_exchange_recording
    text = (root / "README.md").read_text()
    counts = style_counts(language_rows(root))
    assert list(counts) == ["task_aug", "plan", "subtask", "memory", "motion", "vqa"]
    assert counts["task_aug"] == {"rows": 12, "episodes": 3} and counts["plan"] == {"rows": 3, "episodes": 3}
    for style, n in counts.items():
        assert f"| `{style}` | {n['rows']} | {n['episodes']} |" in text
    assert f"]({EXAMPLE})" in text
    image = np.asarray(Image.open(root / EXAMPLE).convert("RGB"))
    assert image.shape == (128 * SCALE, 128 * SCALE, 3)
    yellow = (image[..., 0] > 200) & (image[..., 1] > 200) & (image[..., 2] < 80)
    assert yellow.sum() > 100  # the boxes are drawn


def test_a_dataset_recorded_without_step_language_still_validates(pick_exchange_recording, tmp_path):
    """Paraphrases only (a dataset recorded before the steps): nothing else is asked of it."""
    from dataset_builder.language_check import episode_rows
    from dataset_builder.validate import validate

    _, root, _ = pick_exchange_recording
    copy = tmp_path / "ds"
    shutil.copytree(root, copy)
    (copy / "meta" / SIDECAR).unlink()
    write_language_rows(copy)
    rows = episode_rows(copy)
    assert all(
        {r["style"] for r in ep["persistent"]} == {"task_aug"} and not ep["events"] for ep in rows.values()
    )
    report = validate(copy, decode_video=False)
    assert report.ok, report.text()
