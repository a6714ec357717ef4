"""Auxiliary tag heads: classes from the data, targets, loss, decoding and checkpoints with them."""

import json

import pytest
import torch
from test_models_captioner import VOCAB, make_batch, small_config

from robodesc.constants import BATCH_JOINTS, BATCH_TAGS
from robodesc.metrics import predicted_tag_accuracy, predicted_tag_all
from robodesc.models.captioner import CaptionerConfig, CaptionerModel
from robodesc.models.captioner.tag_head import TagHead
from robodesc.models.captioner.tags import (
    IGNORE_TAG,
    encode_tag_targets,
    predicted_tags,
    tag_classes_of,
    tag_loss,
    tag_tasks_of,
)

torch.set_num_threads(1)

PICK = {"task": "pick", "action": "pick", "agent": "left robot", "object": "mug", "color": "red"}
POUR = {"task": "pour", "action": "pour", "agent": "right robot", "quantity": "fully", "object1": "glass"}
POUR_PARTIAL = {**POUR, "quantity": "partially", "agent": "left robot"}
TAGS = [json.dumps(PICK), json.dumps(POUR), POUR_PARTIAL, json.dumps(PICK)]


def tagged_config(**overrides) -> CaptionerConfig:
    return small_config(tag_classes=tag_classes_of(TAGS), **overrides)


def test_tag_classes_are_sorted_values_per_key_without_task():
    classes = tag_classes_of(TAGS)
    assert "task" not in classes
    assert classes["agent"] == ["left robot", "right robot"]
    assert classes["quantity"] == ["fully", "partially"]
    assert list(classes) == sorted(classes)
    with pytest.raises(ValueError, match="no episodes"):
        tag_classes_of([])


def test_targets_ignore_missing_keys_and_unseen_values():
    classes = tag_classes_of(TAGS)
    unseen = {**PICK, "object": "teapot"}
    targets = encode_tag_targets([PICK, POUR_PARTIAL, unseen], classes, torch.device("cpu"))
    keys = list(classes)
    q, obj, agent = keys.index("quantity"), keys.index("object"), keys.index("agent")
    assert targets[0, q] == IGNORE_TAG  # Pick has no quantity
    assert targets[1, q] == classes["quantity"].index("partially")
    assert targets[1, agent] == classes["agent"].index("left robot")
    assert targets[2, obj] == IGNORE_TAG and targets[0, obj] == classes["object"].index("mug")


def test_tag_loss_counts_only_present_tags():
    classes = tag_classes_of(TAGS)
    targets = encode_tag_targets(TAGS, classes, torch.device("cpu"))
    # Logits that are right exactly where a tag is present: loss ~0, accuracy 1.
    logits = []
    for k, key in enumerate(classes):
        lg = torch.full((len(TAGS), len(classes[key])), -20.0)
        for b in range(len(TAGS)):
            if targets[b, k] != IGNORE_TAG:
                lg[b, targets[b, k]] = 20.0
        logits.append(lg)
    loss, scalars = tag_loss(logits, targets)
    assert float(loss) < 1e-6 and scalars["tag_acc"] == 1.0
    # Now wrong wherever a key has a second value to be wrong with.
    present = targets != IGNORE_TAG
    single = torch.tensor([len(classes[k]) == 1 for k in classes])[None].expand_as(targets)
    loss, scalars = tag_loss([lg.roll(1, dims=1) for lg in logits], targets)
    assert float(loss) > 10
    assert scalars["tag_acc"] == pytest.approx(float((present & single).sum() / present.sum()))
    assert scalars["tag_acc"] < 0.5


def test_head_shapes_and_predicted_tags():
    classes = tag_classes_of(TAGS)
    head = TagHead(16, classes)
    logits, embedded, probe = head(torch.randn(3, 7, 16), torch.randn(3, 16))
    assert probe is None  # no trace, no trace probe
    assert [tuple(lg.shape) for lg in logits] == [(3, len(v)) for v in classes.values()]
    assert embedded.shape == (3, len(classes), 16)
    tags = predicted_tags(logits, classes)
    assert len(tags) == 3 and all(tags[b][k] in classes[k] for b in range(3) for k in classes)


def test_trace_probe_adds_a_linear_read_of_every_step_to_the_logits():
    classes = tag_classes_of(TAGS)
    torch.manual_seed(0)
    head = TagHead(16, classes, joint_dim=14, trace_width=0, trace_steps=8)
    values, init = torch.randn(2, 7, 16), torch.randn(2, 16)
    with pytest.raises(ValueError, match="trace"):
        head(values, init)
    trace = torch.randn(2, 8, 14)
    moved = trace.clone()
    moved[:, 3, 5] += 1.0  # one joint at one mid-trace step: only the probe sees it (no reader)
    (a, _, probe_a), (b, _, _) = head(values, init, trace), head(values, init, moved)
    assert all(not torch.allclose(x, y) for x, y in zip(a, b, strict=True))
    assert [tuple(p.shape) for p in probe_a] == [(2, len(v)) for v in classes.values()]
    assert CaptionerModel(tagged_config()).model.tag_head.probe is not None
    assert CaptionerModel(tagged_config(tag_trace_probe=False)).model.tag_head.probe is None
    assert CaptionerModel(tagged_config(modality="image")).model.tag_head.probe is None


def test_head_is_off_without_classes_and_in_the_thesis_preset():
    assert not small_config().uses_tag_head
    assert BATCH_TAGS not in small_config().train_keys
    assert not CaptionerConfig.preset("thesis", tag_classes=tag_classes_of(TAGS)).uses_tag_head
    config = tagged_config()
    assert config.uses_tag_head and BATCH_TAGS in config.train_keys
    assert CaptionerModel(config).model.tag_head is not None
    assert CaptionerModel(small_config()).model.tag_head is None


@pytest.mark.parametrize(
    "field,value",
    [("tag_classes", {"agent": []}), ("tag_classes", {"agent": "left robot"}), ("tag_loss_weight", -1.0)],
)
def test_bad_tag_config_raises(field, value):
    with pytest.raises(ValueError, match=field):
        small_config(**{field: value})


@pytest.mark.parametrize("modality", ["both", "control", "image"])
def test_forward_adds_tag_loss_and_every_parameter_learns(modality):
    config = tagged_config(modality=modality)
    model = CaptionerModel(config, VOCAB)
    batch = {**make_batch(config), BATCH_TAGS: TAGS}
    loss, scalars = model(batch)
    assert {"caption_loss", "tag_loss", "tag_acc"} <= set(scalars)
    assert scalars["loss"] == pytest.approx(scalars["caption_loss"] + scalars["tag_loss"], rel=1e-5)
    loss.backward()
    no_grad = [n for n, p in model.named_parameters() if p.requires_grad and p.grad is None]
    assert not no_grad
    with pytest.raises(KeyError, match=BATCH_TAGS):
        model({k: v for k, v in batch.items() if k != BATCH_TAGS})


def test_tag_loss_weight_scales_the_tag_term():
    batch_config = tagged_config(dropout=0.0)
    batch = {**make_batch(batch_config), BATCH_TAGS: TAGS}
    torch.manual_seed(0)
    a = CaptionerModel(tagged_config(dropout=0.0, tag_loss_weight=0.0), VOCAB)
    torch.manual_seed(0)
    b = CaptionerModel(tagged_config(dropout=0.0, tag_loss_weight=3.0), VOCAB)
    (_, sa), (_, sb) = a(batch), b(batch)
    assert sa["loss"] == pytest.approx(sa["caption_loss"])
    assert sb["loss"] == pytest.approx(sb["caption_loss"] + 3.0 * sb["tag_loss"], rel=1e-5)


def _train_heads(model: CaptionerModel, batch_of, steps: int) -> None:
    """Adam at 3e-3 on minibatches of 16 from ``batch_of(n) -> (batch, _)``; leaves the model in eval mode."""
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    for _ in range(steps):
        batch, _ = batch_of(16)
        loss, _ = model(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()


@pytest.mark.slow  # a training loop
def test_heads_learn_a_tag_that_only_the_joints_carry():
    """Quantity is encoded in the sign of one joint; the head must learn it (and not from the words)."""
    torch.manual_seed(0)
    config = tagged_config(modality="control", dropout=0.0)
    model = CaptionerModel(config, VOCAB)
    g = torch.Generator().manual_seed(1)

    def batch_of(n: int) -> tuple[dict, list[str]]:
        quantity = torch.randint(0, 2, (n,), generator=g)
        joints = torch.randn(n, config.n_joint_steps, config.joint_dim, generator=g) * 0.1
        joints[:, :, 5] += (quantity.float() * 2 - 1)[:, None]
        tags = [{**POUR, "quantity": ["fully", "partially"][q]} for q in quantity.tolist()]
        batch = make_batch(config, B=n)
        batch[BATCH_JOINTS], batch[BATCH_TAGS] = joints, tags
        return batch, [t["quantity"] for t in tags]

    _train_heads(model, batch_of, steps=60)
    batch, truth = batch_of(64)
    with torch.no_grad():
        memory = model.model.encode(batch)
    got = [t["quantity"] for t in predicted_tags(memory.tag_logits, config.tag_classes)]
    assert sum(a == b for a, b in zip(got, truth, strict=True)) / len(truth) >= 0.95


def test_beam_decoding_and_checkpoint_round_trip_with_heads(tmp_path):
    config = tagged_config()
    model = CaptionerModel(config, VOCAB).eval()
    batch = make_batch(config)
    greedy = model.generate_ids(batch, strategy="greedy").tokens
    beam1 = model.generate_ids(batch, strategy="beam", beam_size=1).tokens
    assert torch.equal(greedy, beam1)
    model.save_pretrained(tmp_path / "ck")
    saved = json.loads((tmp_path / "ck" / "config.json").read_text())
    assert saved["tag_classes"] == config.tag_classes
    loaded = CaptionerModel.from_pretrained(tmp_path / "ck")
    assert loaded.config.tag_classes == config.tag_classes
    beam = model.generate_ids(batch, strategy="beam").tokens
    assert torch.equal(loaded.generate_ids(batch, strategy="beam").tokens, beam)


def test_tag_accuracy_counts_each_key_over_the_episodes_that_have_it():
    predicted = [
        {"agent": "left robot", "quantity": "fully", "object": "mug"},
        {"agent": "left robot", "quantity": "fully", "object": "mug"},
    ]
    acc = predicted_tag_accuracy(predicted, [json.dumps(PICK), POUR_PARTIAL])
    assert acc["agent"] == 100.0  # both left
    assert acc["quantity"] == 0.0  # only the Pour episode counts, and it was partial
    assert acc["object"] == 100.0 and "task" not in acc


def test_tag_all_needs_every_tag_of_the_task_right():
    predicted = [dict(PICK), {**POUR, "quantity": "partially"}, dict(POUR_PARTIAL)]
    overall, per_task = predicted_tag_all(predicted, [json.dumps(PICK), POUR, POUR_PARTIAL])
    assert per_task == {"pick": 100.0, "pour": 50.0}
    assert overall == pytest.approx(200.0 / 3)


def test_predict_tags_is_none_without_heads():
    config = small_config()
    assert CaptionerModel(config, VOCAB).predict_tags(make_batch(config)) is None
    tagged = tagged_config()
    got = CaptionerModel(tagged, VOCAB).predict_tags(make_batch(tagged, B=3))
    assert len(got) == 3 and set(got[0]) == set(tagged.tag_classes)


def test_tag_copy_adds_the_heads_log_probabilities_to_the_words_when_the_gate_opens():
    """Wiring: the gate open on quantity only, the two quantity words differ by log p(partially / fully)."""
    from test_models_captioner import CAPTIONS

    from robodesc.data.vocab import Vocabulary

    vocab = Vocabulary.build([*CAPTIONS, "the red mug was fully poured"])
    config = tagged_config(vocab_size=len(vocab), dropout=0.0)
    assert config.tag_copy and not CaptionerConfig.preset("thesis").tag_copy
    torch.manual_seed(0)
    model = CaptionerModel(config, vocab).eval()
    copy = model.model.tag_copy
    keys, q = list(config.tag_classes), list(config.tag_classes).index("quantity")
    values = config.tag_classes["quantity"]
    with torch.no_grad():
        for p in (*model.model.out.parameters(), *copy.parameters()):
            p.zero_()
        copy["gate"].bias.fill_(-30.0)
        copy["gate"].bias[q] = 30.0
        for v in ("partially", "fully"):
            copy["words"][q].weight[vocab.id_of(v), values.index(v)] = 1.0
    batch = make_batch(config, B=5)
    memory = model.model.encode(batch)
    assert memory.tag_words.shape == (5, len(keys), len(vocab))
    log_p = memory.tag_logits[q].log_softmax(dim=-1)
    want = log_p[:, values.index("partially")] - log_p[:, values.index("fully")]
    tokens = torch.tensor([vocab.encode(CAPTIONS[i % 4], config.max_len, truncate=True) for i in range(5)])
    teacher = model.model.teacher_forced_logits(tokens[:, :-1], memory)  # (B, L-1, V)
    step, _, _ = model.step(tokens[:, 0], memory.init_hidden, memory)  # (B, V)
    for got in (teacher[:, 3], step):
        diff = got[:, vocab.id_of("partially")] - got[:, vocab.id_of("fully")]
        assert torch.allclose(diff, want, atol=1e-4)
    # closed gate: the heads reach no word
    with torch.no_grad():
        copy["gate"].bias[q] = -30.0
    step, _, _ = model.step(tokens[:, 0], memory.init_hidden, memory)
    assert step[:, vocab.id_of("partially")].sub(step[:, vocab.id_of("fully")]).abs().max() < 1e-4
    assert CaptionerModel(tagged_config(tag_copy=False)).model.tag_copy is None
    assert CaptionerModel(small_config()).model.tag_copy is None  # no heads, nothing to copy


def test_image_dropout_zeroes_whole_examples_in_training_only():
    torch.manual_seed(0)
    config = tagged_config(image_dropout=0.5, dropout=0.0)
    model = CaptionerModel(config, VOCAB)
    batch = make_batch(config, B=200)

    def zeroed(m: CaptionerModel) -> int:
        with torch.no_grad():
            values = m.model.encode(batch).image_values  # (B, R, H)
        return int((values.flatten(1).abs().sum(dim=1) == 0).sum())

    assert 70 <= zeroed(model.train()) <= 130
    assert zeroed(model.eval()) == 0
    with model.mc_dropout():
        assert zeroed(model) == 0  # the stochastic forward pass keeps the images
    image_only = CaptionerModel(tagged_config(modality="image", image_dropout=0.5, dropout=0.0), VOCAB)
    assert zeroed(image_only.train()) == 0  # nothing else to read: never dropped
    for bad in (-0.1, 1.0, True, "0.5"):
        with pytest.raises(ValueError, match="image_dropout"):
            tagged_config(image_dropout=bad)


def test_probe_loss_is_the_probes_own_cross_entropy_added_to_the_tag_term():
    config = tagged_config(dropout=0.0, image_dropout=0.0)
    batch = {**make_batch(config), BATCH_TAGS: TAGS}
    torch.manual_seed(0)
    on = CaptionerModel(config, VOCAB)
    off = CaptionerModel(tagged_config(dropout=0.0, image_dropout=0.0, tag_probe_loss=False), VOCAB)
    off.load_state_dict(on.state_dict())
    (loss_on, s_on), (loss_off, s_off) = on(batch), off(batch)
    assert "probe_loss" not in s_off and {"probe_loss", "probe_acc"} <= set(s_on)
    memory = on.model.encode(batch)
    targets = encode_tag_targets(TAGS, config.tag_classes, torch.device("cpu"))
    want, _ = tag_loss(memory.probe_logits, targets)
    assert s_on["probe_loss"] == pytest.approx(float(want.detach()), rel=1e-5)
    assert s_on["tag_loss"] == pytest.approx(s_off["tag_loss"] + s_on["probe_loss"], rel=1e-5)
    assert float(loss_on.detach()) == pytest.approx(float(loss_off.detach()) + s_on["probe_loss"], rel=1e-5)
    assert not CaptionerConfig.preset("thesis").tag_probe_loss


def test_tag_tasks_name_the_actions_that_have_each_key():
    tasks = tag_tasks_of(TAGS)
    assert tasks["quantity"] == ["pour"] and tasks["color"] == ["pick"] and tasks["agent"] == ["pick", "pour"]
    assert "task" not in tasks
    config = small_config().for_training_data(len(VOCAB), TAGS)
    assert config.tag_classes == tag_classes_of(TAGS) and config.tag_tasks == tasks
    thesis = CaptionerConfig.preset("thesis").for_training_data(len(VOCAB), TAGS)  # no heads: no classes
    assert thesis.vocab_size == len(VOCAB) and thesis.tag_classes is None and thesis.tag_tasks is None
    with pytest.raises(ValueError, match="tag_tasks"):
        tagged_config(tag_tasks={"quantity": "pour"})
