"""Auxiliary tag heads: classes from the data, targets, loss, decoding and checkpoints with them."""

import dataclasses
import json

import pytest
import torch
from test_models_captioner import VOCAB, make_batch, small_config

from robodesc.constants import BATCH_JOINTS, BATCH_TAGS
from robodesc.models.captioner import CaptionerConfig, CaptionerModel
from robodesc.models.tag_head import (
    IGNORE_TAG,
    TagHead,
    encode_tag_targets,
    head_accuracy,
    head_all,
    predicted_tags,
    tag_classes_of,
    tag_loss,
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
    logits, embedded = head(torch.randn(3, 7, 16), torch.randn(3, 16))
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
    (a, _), (b, _) = head(values, init, trace), head(values, init, moved)
    assert all(not torch.allclose(x, y) for x, y in zip(a, b, strict=True))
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


def test_head_accuracy_counts_each_key_over_the_episodes_that_have_it():
    predicted = [
        {"agent": "left robot", "quantity": "fully", "object": "mug"},
        {"agent": "left robot", "quantity": "fully", "object": "mug"},
    ]
    acc = head_accuracy(predicted, [json.dumps(PICK), POUR_PARTIAL])
    assert acc["agent"] == 100.0  # both left
    assert acc["quantity"] == 0.0  # only the Pour episode counts, and it was partial
    assert acc["object"] == 100.0 and "task" not in acc


def test_head_all_needs_every_tag_of_the_task_right():
    predicted = [dict(PICK), {**POUR, "quantity": "partially"}, dict(POUR_PARTIAL)]
    overall, per_task = head_all(predicted, [json.dumps(PICK), POUR, POUR_PARTIAL])
    assert per_task == {"pick": 100.0, "pour": 50.0}
    assert overall == pytest.approx(200.0 / 3)


def test_predict_tags_is_none_without_heads():
    config = small_config()
    assert CaptionerModel(config, VOCAB).predict_tags(make_batch(config)) is None
    tagged = tagged_config()
    got = CaptionerModel(tagged, VOCAB).predict_tags(make_batch(tagged, B=3))
    assert len(got) == 3 and set(got[0]) == set(tagged.tag_classes)


def test_heads_decide_bars_the_quantity_words_the_heads_did_not_pick():
    from test_models_captioner import CAPTIONS

    from robodesc.data.vocab import Vocabulary

    vocab = Vocabulary.build([*CAPTIONS, "the red mug was fully poured", "the red mug was completely poured"])
    config = tagged_config(vocab_size=len(vocab), heads_decide=["quantity"])
    assert config.heads_decide == ("quantity",)
    torch.manual_seed(0)
    model = CaptionerModel(config, vocab).eval()
    batch = make_batch(config, B=6)
    memory = model.model.encode(batch)
    predicted = predicted_tags(memory.tag_logits, config.tag_classes)
    banned = model.banned_words(memory)
    words = {w: vocab.id_of(w) for w in ("partially", "fully", "completely")}
    for b, tags in enumerate(predicted):
        barred = {w for w, i in words.items() if banned[b, i]}
        assert barred == ({"fully", "completely"} if tags["quantity"] == "partially" else {"partially"})
    for strategy in ("greedy", "beam"):
        out = model.generate_ids(batch, strategy=strategy, beam_size=3)
        for b in range(6):
            assert not any(banned[b, t] for t in out.tokens[b].tolist())
    # off by default, and only for keys whose words belong to no other key
    assert CaptionerModel(tagged_config(vocab_size=len(vocab)), vocab).banned_words(memory) is None
    with pytest.raises(ValueError, match="heads_decide"):
        tagged_config(heads_decide=["agent"])  # "left"/"right" also name directions


def test_heads_decide_on_objects_and_colours_bars_only_within_the_predicted_action():
    from robodesc.data.vocab import Vocabulary
    from robodesc.models.tag_head import tag_tasks_of

    pour = {**POUR, "color1": "red", "color2": "green", "object2": "small circular bowl"}
    tags = [
        PICK,
        {**PICK, "object": "glass", "color": "blue"},
        pour,
        {**pour, "object1": "mug", "color1": "blue", "color2": "red"},
        {"task": "twist", "action": "twist", "agent": "left robot", "object": "jar lid"},
    ]
    vocab = Vocabulary.build(
        ["the left robot took the red mug", "the blue glass was taken", "a green jar", "a small round bowl"]
        + ["the left robot turned the lid of the jar"]
    )
    keys = ["object", "color", "object1", "color1", "color2", "quantity"]
    config = small_config(
        vocab_size=len(vocab),
        tag_classes=tag_classes_of(tags),
        tag_tasks=tag_tasks_of(tags),
        heads_decide=keys,
    )
    model = CaptionerModel(config, vocab).eval()
    memory = model.model.encode(make_batch(config, B=2))
    chosen = [
        {"action": "pick", "object": "mug", "color": "red"},
        # Pour: the object and colour heads (Pick keys) answer too, and must not bar anything
        {
            "action": "pour",
            "object": "glass",
            "color": "blue",
            "object1": "glass",
            "color1": "red",
            "color2": "green",
        },
    ]
    classes = config.tag_classes
    memory.tag_logits = [
        torch.tensor([[9.0 if v == c.get(key, values[0]) else 0.0 for v in values] for c in chosen])
        for key, values in classes.items()
    ]
    banned = model.banned_words(memory)
    checked = ("mug", "glass", "jar", "lid", "the", "of", "red", "blue", "green")
    barred = [{w for w in checked if banned[b, vocab.id_of(w)]} for b in range(2)]
    # "the lid of the jar" names Twist's jar lid: its content words are barred, "the" and "of" never
    assert barred[0] == {"glass", "jar", "lid", "blue"}  # green is no value of "color" here: not barred
    assert barred[1] == {"mug", "blue"}  # red and green name the two colours of this pour
    no_tasks = dataclasses.replace(config, tag_tasks=None)
    with pytest.raises(ValueError, match="tag_tasks"):
        CaptionerModel(no_tasks, vocab).banned_words(memory)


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


def test_checkpoint_from_before_tag_copy_loads_as_trained(tmp_path):
    """A config.json without the fields added later (tag_copy, image_dropout) loads with them off."""
    config = tagged_config(tag_copy=False)
    model = CaptionerModel(config, VOCAB).eval()
    model.save_pretrained(tmp_path / "old")
    path = tmp_path / "old" / "config.json"
    saved = json.loads(path.read_text())
    del saved["tag_copy"], saved["image_dropout"]
    path.write_text(json.dumps(saved))
    loaded = CaptionerModel.from_pretrained(tmp_path / "old")
    assert loaded.config.tag_copy is False and loaded.config.image_dropout == 0.0
    batch = make_batch(config)
    assert torch.equal(loaded.generate_ids(batch).tokens, model.generate_ids(batch).tokens)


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


def test_tag_copy_starts_from_each_values_own_words():
    from test_models_captioner import CAPTIONS

    from dataset_builder.language.lexicon import value_words
    from robodesc.data.vocab import Vocabulary

    assert value_words("big circular bowl") == {"big", "large", "circular", "round", "bowl"}
    assert value_words("fully") == {"fully", "completely", "entirely"}
    vocab = Vocabulary.build([*CAPTIONS, "the red mug was fully poured"])
    config = tagged_config(vocab_size=len(vocab), tag_copy_init=True)
    keys = list(config.tag_classes)
    words = CaptionerModel(config, vocab).model.tag_copy["words"]
    agent, quantity = words[keys.index("agent")].weight, words[keys.index("quantity")].weight  # (V, n_k)
    left = config.tag_classes["agent"].index("left robot")
    full, partial = (config.tag_classes["quantity"].index(v) for v in ("fully", "partially"))
    assert agent[vocab.id_of("left"), left] == 1.0 and agent[vocab.id_of("right"), left] == 0.0
    assert not agent[vocab.id_of("robot")].any()  # in every agent value: left to the decoder
    assert quantity[vocab.id_of("fully"), full] == 1.0 and quantity[vocab.id_of("partially"), partial] == 1.0
    assert quantity.sum() == 2.0  # no other word of the vocabulary names a quantity
    torch.manual_seed(0)
    random = CaptionerModel(tagged_config(vocab_size=len(vocab)), vocab)  # the default
    assert (random.model.tag_copy["words"][keys.index("quantity")].weight != 0).float().mean() > 0.9


def test_tag_copy_by_task_weighs_each_key_by_the_actions_that_have_it():
    from robodesc.models.tag_head import tag_tasks_of

    tasks = tag_tasks_of(TAGS)
    assert tasks["quantity"] == ["pour"] and tasks["color"] == ["pick"] and tasks["agent"] == ["pick", "pour"]
    config = tagged_config(dropout=0.0, image_dropout=0.0, tag_copy_by_task=True, tag_tasks=tasks)
    torch.manual_seed(0)
    model = CaptionerModel(config, VOCAB).eval()
    batch = make_batch(config, B=3)
    memory = model.model.encode(batch)
    keys, actions = list(config.tag_classes), config.tag_classes["action"]
    p_pour = memory.tag_logits[keys.index("action")].softmax(dim=-1)[:, actions.index("pour")]
    weights = model.model.key_weights(memory.tag_logits)  # (B, K)
    assert torch.allclose(weights[:, keys.index("quantity")], p_pour)
    assert torch.allclose(weights[:, keys.index("color")], 1 - p_pour)
    assert torch.allclose(weights[:, keys.index("agent")], torch.ones(3))
    plain = CaptionerModel(dataclasses.replace(config, tag_copy_by_task=False), VOCAB).eval()
    plain.load_state_dict(model.state_dict())
    unweighted = plain.model.encode(batch).tag_words
    assert torch.allclose(memory.tag_words, unweighted * weights[:, :, None])
    with pytest.raises(ValueError, match="tag_tasks"):
        tagged_config(tag_tasks={"quantity": "pour"})
    no_action = small_config(tag_classes={"quantity": ["fully"]}, tag_copy_by_task=True, tag_tasks=tasks)
    with pytest.raises(ValueError, match="'action'"):
        CaptionerModel(no_action)


def test_tag_copy_init_leaves_words_of_two_keys_of_one_task_to_the_decoder():
    from robodesc.models.tag_head import tag_tasks_of

    pour = [
        {**POUR, "color1": "red", "color2": "blue"},
        {**POUR_PARTIAL, "color1": "blue", "color2": "red"},
        {**PICK, "color": "blue"},
    ]
    vocab = _vocab_with(["the red mug was fully poured into the blue bowl by the left robot"])
    classes, tasks = tag_classes_of(pour), tag_tasks_of(pour)
    config = small_config(tag_classes=classes, tag_tasks=tasks, tag_copy_init=True, vocab_size=len(vocab))
    keys = list(config.tag_classes)
    words = CaptionerModel(config, vocab).model.tag_copy["words"]
    red = vocab.id_of("red")
    assert not words[keys.index("color1")].weight[red].any()  # also a colour of the bowl (color2)
    assert not words[keys.index("color2")].weight[red].any()
    # Pick's colour shares no task with Pour's colours: it keeps its words
    assert words[keys.index("color")].weight[vocab.id_of("blue"), 0] == 1.0
    assert words[keys.index("quantity")].weight[vocab.id_of("fully")].sum() == 1.0


def _vocab_with(sentences: list[str]):
    from test_models_captioner import CAPTIONS

    from robodesc.data.vocab import Vocabulary

    return Vocabulary.build([*CAPTIONS, *sentences])


# ------------------------------------------------------------------------------------ per-task trace probe
def test_task_normalizer_standardises_each_task_with_its_own_statistics():
    from robodesc.models.normalize import TASK_Z_CLIP, TaskJointNormalizer

    g = torch.Generator().manual_seed(0)
    traces = torch.randn(60, 8, 14, generator=g)
    tasks = torch.tensor([0] * 30 + [1] * 29 + [2])  # task 2 has one episode, task 3 none
    traces[tasks == 1] = 5.0 + 0.05 * traces[tasks == 1]  # task 1: a small spread around another level
    norm = TaskJointNormalizer(4, 8, 14)
    norm.fit(traces, tasks)
    out = norm(traces)  # (60, 4, 8, 14)
    assert out.shape == (60, 4, 8, 14)
    own = out[tasks == 1, 1]
    torch.testing.assert_close(own.mean(0), torch.zeros(8, 14), atol=1e-3, rtol=0)
    torch.testing.assert_close(own.std(0, unbiased=False), torch.ones(8, 14), atol=1e-3, rtol=0)
    # the same traces read with task 0's statistics are ~5 deviations off, with its spread squeezed
    assert float(out[tasks == 1, 0].mean()) > 3.0
    assert float(out.abs().max()) == TASK_Z_CLIP  # read with other tasks' statistics: clipped, not huge
    assert torch.equal(norm.mean[2], torch.zeros(8, 14)) and torch.equal(norm.std[3], torch.ones(8, 14))
    with pytest.raises(ValueError, match="tasks"):
        norm.fit(traces, torch.full((60,), 4))
    with pytest.raises(ValueError, match=r"\(N >= 1, 8, 14\)"):
        norm.fit(torch.zeros(3, 9, 14), torch.zeros(3))


def test_task_probe_reads_the_trace_with_the_predicted_actions_probe():
    classes = tag_classes_of(TAGS)  # actions: pick, pour
    torch.manual_seed(0)
    head = TagHead(16, classes, joint_dim=14, trace_width=0, trace_steps=8, task_probe=True)
    raw = torch.randn(2, 8, 14)
    with torch.no_grad():
        head.task_weight[1].normal_()  # only pour's probe reads anything
    pick_sure = torch.tensor([[20.0, -20.0]]).expand(2, 2)
    pour_sure = -pick_sure
    assert torch.allclose(head.task_probe_logits(raw, pick_sure), torch.zeros(2, sum(head.sizes)), atol=1e-6)
    assert not torch.allclose(head.task_probe_logits(raw, pour_sure), torch.zeros(2, sum(head.sizes)))
    values, init, trace = torch.randn(2, 7, 16), torch.randn(2, 16), torch.randn(2, 8, 14)
    with pytest.raises(ValueError, match="raw_trace"):
        head(values, init, trace)
    logits, _, probe = head(values, init, trace, return_probe=True, raw_trace=raw)
    plain = TagHead(16, classes, joint_dim=14, trace_width=0, trace_steps=8)
    plain.load_state_dict(head.state_dict(), strict=False)
    base, _, base_probe = plain(values, init, trace, return_probe=True)
    moved = [not torch.allclose(a, b) for a, b in zip(probe, base_probe, strict=True)]
    assert any(moved)  # the per-task term is part of the probe's own logits (its loss trains it)
    with pytest.raises(ValueError, match="action"):
        TagHead(16, {"agent": ["a", "b"]}, joint_dim=14, trace_steps=8, task_probe=True)
    with pytest.raises(ValueError, match="joint trace"):
        TagHead(16, classes, task_probe=True)


def test_task_probe_weights_pay_an_l2_penalty_in_the_loss():
    config = tagged_config(dropout=0.0, image_dropout=0.0, tag_task_probe=True, tag_task_probe_l2=0.0)
    batch = {**make_batch(config), BATCH_TAGS: TAGS}
    torch.manual_seed(0)
    free = CaptionerModel(config, VOCAB)
    with torch.no_grad():
        free.model.tag_head.task_weight.normal_(std=0.1)
    paid = CaptionerModel(dataclasses.replace(config, tag_task_probe_l2=0.5), VOCAB)
    paid.load_state_dict(free.state_dict())
    (loss_free, _), (loss_paid, scalars) = free(batch), paid(batch)
    penalty = 0.5 * float(free.model.tag_head.task_weight.detach().square().sum())
    assert scalars["task_probe_l2"] == pytest.approx(penalty, rel=1e-5)
    assert float(loss_paid.detach()) == pytest.approx(float(loss_free.detach()) + penalty, rel=1e-5)
    with pytest.raises(ValueError, match="tag_task_probe_l2"):
        tagged_config(tag_task_probe_l2=-1.0)


def test_task_probe_config_switch_thesis_preset_and_older_checkpoints(tmp_path):
    assert CaptionerModel(tagged_config(tag_task_probe=True)).model.tag_head.task_norm is not None
    assert CaptionerModel(tagged_config()).model.tag_head.task_norm is None
    # only with the trace probe and the joints
    assert (
        CaptionerModel(tagged_config(tag_task_probe=True, modality="image")).model.tag_head.task_norm is None
    )
    assert not CaptionerConfig.preset("thesis").tag_task_probe
    model = CaptionerModel(tagged_config(), VOCAB).eval()
    model.save_pretrained(tmp_path / "old")
    path = tmp_path / "old" / "config.json"
    saved = json.loads(path.read_text())
    del saved["tag_task_probe"]
    path.write_text(json.dumps(saved))
    assert CaptionerModel.from_pretrained(tmp_path / "old").config.tag_task_probe is False


def _heads_read_pick_object_squeezed_by_pour(steps: int = 150, **options) -> float:
    """Pick's object is a 0.05 shift of one channel that Pour moves by up to 3; share of picks named right."""
    from robodesc.models.normalize import fit_joint_normalizers, fit_task_normalizers

    torch.manual_seed(0)
    classes = tag_classes_of([*TAGS, {**PICK, "object": "glass"}])
    options = {"tag_grasp_bins": 0, "tag_task_probe": False, **options}  # only the probe under test
    config = small_config(tag_classes=classes, modality="control", dropout=0.0, tag_trace_width=0, **options)
    model = CaptionerModel(config, VOCAB)
    g = torch.Generator().manual_seed(1)
    actions = config.tag_classes["action"]

    def batch_of(n: int) -> tuple[dict, list[dict]]:
        is_pick = torch.rand(n, generator=g) < 0.5
        mug = torch.randint(0, 2, (n,), generator=g).bool()
        joints = torch.randn(n, config.n_joint_steps, config.joint_dim, generator=g) * 0.01
        joints[:, :, 6] += torch.where(is_pick, 0.05 * mug.float(), 3.0 * torch.rand(n, generator=g))[:, None]
        tags = [
            {**PICK, "object": "mug" if m else "glass"} if p else {**POUR}
            for p, m in zip(is_pick.tolist(), mug.tolist(), strict=True)
        ]
        batch = make_batch(config, B=n)
        batch[BATCH_JOINTS], batch[BATCH_TAGS] = joints, tags
        return batch, tags

    fit_batch, fit_tags = batch_of(400)
    fit_joint_normalizers(model, fit_batch[BATCH_JOINTS])
    task_ids = torch.tensor([actions.index(t["action"]) for t in fit_tags])
    assert fit_task_normalizers(model, fit_batch[BATCH_JOINTS], task_ids) == int(config.tag_task_probe)
    _train_heads(model, batch_of, steps)
    batch, tags = batch_of(200)
    with torch.no_grad():
        got = predicted_tags(model.model.encode(batch).tag_logits, config.tag_classes)
    picks = [(p["object"], t["object"]) for p, t in zip(got, tags, strict=True) if t["action"] == "pick"]
    return sum(a == b for a, b in picks) / len(picks)


def test_task_probe_learns_a_tag_the_global_statistics_squeeze():
    assert _heads_read_pick_object_squeezed_by_pour(tag_task_probe=True) >= 0.95
    assert _heads_read_pick_object_squeezed_by_pour(tag_task_probe=False) < 0.8


def test_grasp_probe_reads_how_far_the_gripper_closed():
    """The same squeezed tag, read off the gripper channel's most-closed value on bins."""
    assert _heads_read_pick_object_squeezed_by_pour(steps=300, tag_grasp_bins=256) >= 0.95
    assert _heads_read_pick_object_squeezed_by_pour(steps=300) < 0.8


def test_grasp_features_put_each_grippers_most_closed_value_on_its_bin():
    from robodesc.models.tag_head import GRASP_RANGE, GRIPPER_CHANNELS

    classes = tag_classes_of(TAGS)
    head = TagHead(16, classes, joint_dim=14, trace_width=0, grasp_bins=24)
    raw = torch.ones(3, 10, 14)
    raw[0, 4, 6], raw[0, 7, 13] = 0.6, 0.3  # the left gripper closed to 0.6 once, the right to 0.3
    raw[1, :, 6] = -3.0  # below the range: the first bin, not nothing
    raw[2, 2, 13] = 0.6
    bins = head.grasp_features(raw).view(3, 2, 24)
    torch.testing.assert_close(bins.sum(-1), torch.ones(3, 2))
    centers = torch.linspace(*GRASP_RANGE, 24)
    nearest = lambda v: int((centers - v).abs().argmin())  # noqa: E731
    assert bins[0].argmax(-1).tolist() == [nearest(0.6), nearest(0.3)]
    assert bins[1, 0].argmax() == 0 and bins[2, 1].argmax() == nearest(0.6) == bins[0, 0].argmax()
    assert GRIPPER_CHANNELS == (6, 13)
    with pytest.raises(ValueError, match="raw_trace"):
        head(torch.randn(3, 7, 16), torch.randn(3, 16), raw)
    with pytest.raises(ValueError, match="action"):
        TagHead(16, {"agent": ["a", "b"]}, joint_dim=14, grasp_bins=8)
    with pytest.raises(ValueError, match="joint trace"):
        TagHead(16, classes, grasp_bins=8)
    with pytest.raises(ValueError, match="tag_grasp_bins"):
        small_config(tag_grasp_bins=1)
    assert CaptionerModel(tagged_config(tag_grasp_bins=8)).model.tag_head.grasp_weight is not None
    assert (
        CaptionerModel(tagged_config(tag_grasp_bins=8, modality="image")).model.tag_head.grasp_weight is None
    )
    assert CaptionerConfig.preset("thesis").tag_grasp_bins == 0
    # it answers for the held object's keys only: Pour's quantity is not read off a grasp
    with torch.no_grad():
        head.grasp_weight.normal_()
    action = torch.tensor([[5.0, -5.0]]).expand(3, 2)
    out = dict(zip(head.keys, head.grasp_logits(raw, action).split(head.sizes, dim=-1), strict=True))
    assert (
        out["object"].abs().sum() > 0 and out["quantity"].abs().sum() == 0 and out["agent"].abs().sum() == 0
    )
