"""Fitted trace probes: what they fit, what they refuse, how they decide decoding, checkpoints with them."""

import pytest
import torch
from test_models_captioner import make_batch, small_config

from robodesc.constants import BATCH_JOINTS
from robodesc.data.vocab import Vocabulary
from robodesc.models.captioner import CaptionerModel
from robodesc.models.captioner.tags import encode_tag_targets, predicted_tags, tag_classes_of, tag_tasks_of
from robodesc.models.captioner.trace_probe import (
    GRASP_RANGE,
    GRIPPER_CHANNELS,
    UNSEEN_LOGIT,
    TraceProbe,
    format_probe_report,
    grasp_bins,
)

torch.set_num_threads(1)

T, D = 8, 14
WIDTH = {"mug": 0.64, "can": 0.61, "glass": 0.52}  # how far the gripper closes on each object
WRIST = 5  # the left arm's wrist_3 channel


def episodes(n: int, seed: int) -> tuple[torch.Tensor, list[dict]]:
    """Synthetic traces whose tags are written in them as the real ones are.

    Pick's object in the left gripper's most-closed value, Pour's quantity in how far the wrist tilts
    mid-trace; Exchange's object (glass or mug) in the grasp width too; colours and Pour's bowl random.
    """
    g = torch.Generator().manual_seed(seed)
    traces, tags = [], []
    for i in range(n):
        x = 0.1 * torch.randn(T, D, generator=g)  # scripted motions vary little from episode to episode
        x[:, list(GRIPPER_CHANNELS)] = 1.0
        action = ("pick", "pour", "exchange", "twist")[i % 4]
        color = ("red", "blue")[int(torch.randint(2, (1,), generator=g))]
        if action in ("pick", "exchange"):
            pair = ("mug", "can") if action == "pick" else ("glass", "mug")
            obj = pair[int(torch.randint(2, (1,), generator=g))]
            x[T // 2 :, GRIPPER_CHANNELS[0]] = WIDTH[obj] + 0.002 * torch.randn(1, generator=g)
            tags.append({"task": action, "action": action, "object": obj, "color": color})
        elif action == "pour":
            full = bool(torch.randint(2, (1,), generator=g))
            x[2:6, WRIST] += 2.0 if full else 0.8
            bowl = ("small bowl", "big bowl")[int(torch.randint(2, (1,), generator=g))]
            tags.append(
                {
                    "task": "pour",
                    "action": "pour",
                    "quantity": "fully" if full else "partially",
                    "object2": bowl,
                    "color1": color,
                }
            )
        else:
            tags.append({"task": "twist", "action": "twist", "object": "jar lid"})
        traces.append(x)
    return torch.stack(traces), tags


TRAIN = episodes(160, 0)
CLASSES = tag_classes_of(TRAIN[1])


def fitted_probe() -> tuple[TraceProbe, dict]:
    probe = TraceProbe(CLASSES, T, D, grasp_bins=64)
    report = probe.fit(*TRAIN)
    return probe, report


def test_probe_fits_what_the_trace_says_and_refuses_what_it_does_not():
    probe, report = fitted_probe()
    assert "color" not in probe.keys and "color1" not in probe.keys  # the trace never sees colours
    assert report["pick"]["object"] >= 0.95 and report["exchange"]["object"] >= 0.95
    assert report["pour"]["quantity"] >= 0.95
    assert report["pour"]["object2"] < 0.8  # the bowl is not in the trace: cross-validation says so
    assert "twist" not in report  # one value only (the jar lid): nothing to decide
    assert "pick" in format_probe_report(report) and "none" in format_probe_report({})
    answering = probe.answering(0.9)
    assert answering["pick"]["object"] >= 0.95 and "object2" not in answering.get("pour", {})
    # on fresh episodes, under each episode's own action
    x, tags = episodes(80, 1)
    targets = encode_tag_targets(tags, CLASSES, torch.device("cpu"))
    keys = list(CLASSES)
    action = targets[:, keys.index("action")]
    logits, accuracy = probe(x, action)
    for j, key in enumerate(probe.keys):
        truth = targets[:, keys.index(key)]
        answered = (accuracy[:, j] >= 0.9) & (truth >= 0)
        if key in ("object", "quantity"):
            assert answered.sum() >= 20
            assert bool((logits[j].argmax(1)[answered] == truth[answered]).all()), key
        else:
            assert not answered.any(), key  # the bowl probe never answers


def test_a_value_never_seen_with_an_action_is_never_predicted_for_it():
    probe, _ = fitted_probe()
    objects = CLASSES["object"]
    pick = torch.full((4,), CLASSES["action"].index("pick"))
    x = torch.ones(4, T, D)
    x[:, :, GRIPPER_CHANNELS[0]] = WIDTH["glass"]  # a glass grasp width, but glass was never picked
    logits, accuracy = probe(x, pick)
    obj = logits[probe.keys.index("object")]
    assert bool((obj[:, objects.index("glass")] <= UNSEEN_LOGIT / 2).all())
    assert set(obj.argmax(1).tolist()) <= {objects.index("mug"), objects.index("can")}
    # ... and a grasp unlike every training pick is not named at all (a variant object, say)
    assert float(accuracy[:, probe.keys.index("object")].max()) == 0.0
    x[:, :, GRIPPER_CHANNELS[0]] = WIDTH["mug"] + 0.001  # like the training mugs: answered
    assert float(probe(x, pick)[1][:, probe.keys.index("object")].min()) >= 0.95
    x[:, :, GRIPPER_CHANNELS[0]] = WIDTH["mug"] + 0.006  # 6 mm of gripper travel off every training grasp
    assert float(probe(x, pick)[1][:, probe.keys.index("object")].max()) == 0.0


def test_fit_rejects_mismatched_inputs_and_needs_an_action_key():
    probe = TraceProbe(CLASSES, T, D, grasp_bins=8)
    with pytest.raises(ValueError, match="one tag set per trace"):
        probe.fit(TRAIN[0][:5], TRAIN[1][:4])
    with pytest.raises(ValueError, match="per action"):
        TraceProbe({"object": ["mug"]}, T, D)


def captioner_with_probe(**overrides) -> CaptionerModel:
    vocab = Vocabulary.build(
        ["the left robot took the red mug", "the blue can was taken", "a glass was handed over"]
        + ["the right robot fully poured it into the small bowl", "partially into the big bowl"]
    )
    config = small_config(
        vocab_size=len(vocab), tag_classes=CLASSES, tag_tasks=tag_tasks_of(TRAIN[1]), **overrides
    )
    model = CaptionerModel(config, vocab).eval()
    model.fit_data_statistics(*TRAIN)
    norm = model.model.joint_encoder.norm
    torch.testing.assert_close(norm.mean, TRAIN[0].mean(0))  # the encoder's standardisation too
    if model.model.trace_probe is not None:
        assert float(model.model.trace_probe.accuracy.max()) > 0.9
    return model


def test_the_probe_decides_decoding_over_the_heads_where_it_answers():
    model = captioner_with_probe()
    assert model.config.uses_trace_probe and model.decoding_options().keys() == {"trace_probe"}
    keys = list(CLASSES)
    x, tags = episodes(8, 2)
    batch = make_batch(model.config, B=8)
    batch[BATCH_JOINTS] = x
    memory = model.model.encode(batch)
    # the heads (untrained) say every episode is a Pick of a glass, fully poured
    chosen = {"action": "pick", "object": "glass", "quantity": "fully"}
    memory.tag_logits = [
        torch.tensor([[9.0 if v == chosen.get(key, values[0]) else 0.0 for v in values]] * 8)
        for key, values in CLASSES.items()
    ]
    memory.trace_logits, memory.probe_decides = model.model.probe_answers(memory.tag_logits, x)
    decides = memory.probe_decides[:, keys.index("object")].tolist()
    # Pick's object: the probe answers for the picks, not for a pour or twist grasp read as a pick's
    assert all(decides[b] for b, t in enumerate(tags) if t["action"] == "pick")
    assert not any(decides[b] for b, t in enumerate(tags) if t["action"] in ("pour", "twist"))
    assert not memory.probe_decides[:, keys.index("color")].any()
    banned = model.banned_words(memory)
    vocab = model.vocab
    for b, t in enumerate(tags):
        if t["action"] == "pick":  # the trace's object is allowed, the heads' glass and the other are not
            other = ({"mug", "can"} - {t["object"]}).pop()
            assert not banned[b, vocab.id_of(t["object"])] and banned[b, vocab.id_of("glass")]
            assert banned[b, vocab.id_of(other)]
    answered = predicted_tags(memory.answer_logits(), CLASSES)  # the model's answer: the probe's object
    picks = [b for b, t in enumerate(tags) if t["action"] == "pick"]
    assert picks and [answered[b]["object"] for b in picks] == [tags[b]["object"] for b in picks]
    assert all(a["quantity"] == "fully" for a in answered)  # Pick has no quantity: the heads' answer stays
    assert len(model.predict_tags(batch)) == 8
    memory.probe_decides[:] = False  # a probe that answers nowhere bars nothing
    assert model.banned_words(memory) is None


def test_the_probe_is_a_decoding_option_that_can_be_switched_off():
    model = captioner_with_probe()
    x, tags = episodes(8, 2)
    batch = make_batch(model.config, B=8)
    batch[BATCH_JOINTS] = x
    on = model.encode_for_decoding(batch, frozenset())
    off = model.encode_for_decoding(batch, frozenset({"trace_probe"}))
    assert on.probe_decides is not None and bool(on.probe_decides.any())
    assert off.probe_decides is None and off.trace_logits is None and off.banned is None
    heads_only = predicted_tags(model.model.encode(batch).tag_logits, CLASSES)
    assert model.predict_tags(batch, off=["trace_probe"]) == heads_only
    report = model.decoding_report()
    assert report["trace_probe"]["pick"]["object"] >= 0.95 and model.decoding_report(["trace_probe"]) == {}
    # the words the probe bars never appear in what it decodes; without it the same weights decode freely
    for strategy in ("greedy", "beam"):
        out = model.generate_ids(batch, strategy=strategy, beam_size=3)
        assert not any(on.banned[b, t] for b in range(8) for t in out.tokens[b].tolist())
    with pytest.raises(ValueError, match=r"no decoding option \['trace'\].*\['trace_probe'\]"):
        model.generate_ids(batch, off=["trace"])
    plain = captioner_with_probe(trace_probe=False)
    assert plain.model.trace_probe is None and plain.decoding_options() == {}
    with pytest.raises(ValueError, match="none"):
        plain.generate_ids(batch, off=["trace_probe"])


def test_checkpoints_keep_the_fitted_probe(tmp_path):
    model = captioner_with_probe()
    model.save_pretrained(tmp_path / "new")
    loaded = CaptionerModel.from_pretrained(tmp_path / "new")
    assert torch.equal(loaded.model.trace_probe.accuracy, model.model.trace_probe.accuracy)
    assert torch.equal(loaded.model.trace_probe.grasp_support, model.model.trace_probe.grasp_support)
    assert float(loaded.model.trace_probe.accuracy.max()) > 0.9


def test_banned_words_keep_the_words_of_another_key_of_the_action():
    """Where the probe decides Pour's container, a rival container's word that names the bowl stays."""
    pour = {"task": "pour", "action": "pour", "quantity": "fully"}
    tags = [{**pour, "object1": "glass", "object2": "mug"}, {**pour, "object1": "mug", "object2": "bowl"}]
    tags += [
        {"task": "pick", "action": "pick", "object": "can"},
        {"task": "pick", "action": "pick", "object": "jar"},
    ]
    vocab = Vocabulary.build(["the glass was poured into the mug", "a bowl", "the can and the jar"])
    classes = tag_classes_of(tags)
    config = small_config(vocab_size=len(vocab), tag_classes=classes, tag_tasks=tag_tasks_of(tags))
    model = CaptionerModel(config, vocab).eval()
    memory = model.model.encode(make_batch(config, B=2))
    chosen = [
        {"action": "pour", "object1": "glass", "object2": "mug"},
        {"action": "pour", "object1": "glass"},
    ]
    chosen[1]["object2"] = "bowl"
    memory.tag_logits = [
        torch.tensor([[9.0 if v == c.get(key, values[0]) else 0.0 for v in values] for c in chosen])
        for key, values in classes.items()
    ]
    keys = list(classes)
    memory.probe_decides = torch.zeros(2, len(keys), dtype=torch.bool)
    memory.probe_decides[:, keys.index("object1")] = True
    memory.probe_decides[:, keys.index("object")] = True  # a Pick key: never barred in a Pour
    memory.trace_logits = [torch.zeros_like(lg) for lg in memory.tag_logits]
    memory.trace_logits[keys.index("object1")] = memory.tag_logits[keys.index("object1")]
    barred = [
        {w for w in ("glass", "mug", "bowl", "can", "jar") if model.banned_words(memory)[b, vocab.id_of(w)]}
        for b in range(2)
    ]
    assert barred == [set(), {"mug"}]  # "mug" names the bowl of the first pour: kept there


def test_grasp_features_put_each_grippers_most_closed_value_on_its_bin():
    raw = torch.ones(3, 10, 14)
    raw[0, 4, 6], raw[0, 7, 13] = 0.6, 0.3  # the left gripper closed to 0.6 once, the right to 0.3
    raw[1, :, 6] = -3.0  # below the range: the first bin, not nothing
    raw[2, 2, 13] = 0.6
    centers = torch.linspace(*GRASP_RANGE, 24)
    bins = grasp_bins(raw, centers).view(3, 2, 24)
    torch.testing.assert_close(bins.sum(-1), torch.ones(3, 2))
    nearest = lambda v: int((centers - v).abs().argmin())  # noqa: E731
    assert bins[0].argmax(-1).tolist() == [nearest(0.6), nearest(0.3)]
    assert bins[1, 0].argmax() == 0 and bins[2, 1].argmax() == nearest(0.6) == bins[0, 0].argmax()


def test_the_thesis_preset_and_image_only_models_have_no_probe():
    from robodesc.models.captioner import CaptionerConfig

    assert not CaptionerConfig.preset("thesis").trace_probe
    image = small_config(modality="image", tag_classes=CLASSES, tag_tasks=tag_tasks_of(TRAIN[1]))
    assert not image.uses_trace_probe
    with pytest.raises(ValueError, match="trace_probe_min_accuracy"):
        small_config(trace_probe_min_accuracy=0.0)
