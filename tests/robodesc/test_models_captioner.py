import dataclasses
import itertools
import json
import math
from types import SimpleNamespace

import pytest
import torch
from tag_examples import CAPTION_TAGS, CAPTIONS

from robodesc.constants import (
    BATCH_GEOMETRY,
    BATCH_HELD,
    BATCH_IMAGES,
    BATCH_JOINTS,
    BATCH_REGIONS,
    BATCH_ROLES,
    BATCH_TARGET,
    BATCH_TOKENS,
    BATCH_WHITE,
    CONFIG_FILE,
    TOKENIZER_FILE,
    WEIGHTS_FILE,
)
from robodesc.data.dataset import role_targets
from robodesc.data.grounding import GEOMETRY_NAMES, HELD_CROP, TARGET_CROP
from robodesc.data.vocab import EOS_ID, PAD_ID, SOS_ID, Vocabulary
from robodesc.models import MODELS, ModelConfig, make_model
from robodesc.models.captioner import CaptionerConfig, CaptionerModel, Modality

torch.set_num_threads(1)

VOCAB = Vocabulary.build(CAPTIONS)
COMBOS = [(m, b) for m in ("both", "control", "image") for b in ("efficientnet_lite0", "cnn")]


def small_config(**overrides) -> CaptionerConfig:
    """A fast config for tests: narrow, short joint trace, small CNN input."""
    values = {
        "hidden": 32,
        "embed_dim": 16,
        "n_joint_steps": 8,
        "image_size": 32,
        "cnn_channels": (8, 8, 16, 16),
        "vocab_size": len(VOCAB),
        "max_len": 27,
        "grounded": False,
    }
    values.update(overrides)
    return CaptionerConfig(**values)


def make_batch(config: CaptionerConfig, B: int = 4, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    captions = [CAPTIONS[i % len(CAPTIONS)] for i in range(B)]
    batch = {
        BATCH_REGIONS: torch.rand(B, config.n_regions, config.feature_dim, generator=g),
        # Blocky random images: per-pixel noise would average out in the CNN's pooling.
        BATCH_IMAGES: torch.nn.functional.interpolate(
            torch.rand(B * config.n_images, 3, 4, 4, generator=g), size=config.image_size
        ).view(B, config.n_images, 3, config.image_size, config.image_size),
        BATCH_JOINTS: torch.randn(B, config.n_joint_steps, config.trace_dim, generator=g),
    }
    if config.grounded:
        batch[BATCH_GEOMETRY] = torch.randn(B, len(GEOMETRY_NAMES), generator=g)
        batch[BATCH_ROLES] = torch.stack(
            [role_targets(json.dumps(CAPTION_TAGS[i % len(CAPTION_TAGS)])) for i in range(B)]
        )
        batch[BATCH_HELD] = torch.randint(
            0, 256, (B, 3, HELD_CROP, HELD_CROP), generator=g, dtype=torch.uint8
        )
        batch[BATCH_TARGET] = torch.randint(
            0, 256, (B, 3, TARGET_CROP, TARGET_CROP), generator=g, dtype=torch.uint8
        )
        batch[BATCH_WHITE] = torch.full((B, 3), 250.0)
    if config.vocab_size == len(VOCAB):
        batch[BATCH_TOKENS] = torch.tensor([VOCAB.encode(c, config.max_len, truncate=True) for c in captions])
    return batch


# ------------------------------------------------------------------------------------------------ config
@pytest.mark.parametrize("name", sorted(MODELS))
def test_registry_defaults_construct(name):
    config_cls, model_cls = MODELS[name]
    config = config_cls()
    assert config.type == name
    model = make_model(config)
    assert isinstance(model, model_cls) and model.num_parameters() > 0


def test_presets():
    thesis = CaptionerConfig.preset("thesis")
    assert (thesis.hidden, thesis.n_joint_steps, thesis.embed_dim, thesis.max_len, thesis.beam_size) == (
        1024,
        270,
        256,
        27,
        5,
    )
    assert CaptionerConfig.preset("cpu") == CaptionerConfig()
    assert CaptionerConfig.preset("thesis", modality="image").modality == "image"
    with pytest.raises(ValueError, match="`name`"):
        CaptionerConfig.preset("huge")


def test_config_parses_from_cli_with_draccus():
    draccus = pytest.importorskip("draccus")

    @dataclasses.dataclass
    class TrainLike:
        model: ModelConfig = dataclasses.field(default_factory=CaptionerConfig)

    args = [
        "--model.type=captioner",
        "--model.hidden=64",
        "--model.modality=image",
        "--model.cnn_channels=[8,16]",
    ]
    parsed = draccus.parse(TrainLike, args=args).model
    assert parsed == CaptionerConfig(hidden=64, modality="image", cnn_channels=(8, 16))
    assert isinstance(parsed.modality, Modality)
    assert draccus.parse(TrainLike, args=[]).model == CaptionerConfig()


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("modality", "audio"),
        ("backbone", "resnet50"),
        ("hidden", 0),
        ("hidden", 2.5),
        ("embed_dim", -1),
        ("n_joint_steps", 0),
        ("vocab_size", 3),
        ("max_len", 2),
        ("beam_size", 0),
        ("dropout", 1.0),
        ("dropout", -0.1),
        ("cnn_channels", ()),
        ("image_size", 8),
    ],
)
def test_config_bad_values_raise(field, value):
    with pytest.raises(ValueError, match=f"`{field}`") as info:
        CaptionerConfig(**{field: value})
    assert repr(value) in str(info.value) or str(value) in str(info.value)


@pytest.mark.parametrize(
    ("modality", "backbone", "keys"),
    [
        ("both", "efficientnet_lite0", (BATCH_REGIONS, BATCH_JOINTS)),
        ("both", "cnn", (BATCH_IMAGES, BATCH_JOINTS)),
        ("control", "cnn", (BATCH_JOINTS,)),
        ("image", "efficientnet_lite0", (BATCH_REGIONS,)),
        ("image", "cnn", (BATCH_IMAGES,)),
    ],
)
def test_config_declares_data_needs(modality, backbone, keys):
    config = CaptionerConfig(modality=modality, backbone=backbone, grounded=False)
    assert config.input_keys == keys
    assert config.train_keys == (*keys, BATCH_TOKENS)
    assert config.n_regions == 50 and config.regions_per_image == 25
    assert config.feature_dim == (1280 if backbone == "efficientnet_lite0" else 256)


def test_grounded_config_declares_its_inputs_and_targets():
    config = CaptionerConfig()  # grounded by default
    assert config.input_keys == (
        BATCH_REGIONS,
        BATCH_JOINTS,
        BATCH_GEOMETRY,
        BATCH_HELD,
        BATCH_TARGET,
        BATCH_WHITE,
    )
    assert config.train_keys[-2:] == (BATCH_TOKENS, BATCH_ROLES) and config.trace_dim == 28
    control = CaptionerConfig(modality="control")
    assert control.input_keys == (BATCH_JOINTS, BATCH_GEOMETRY) and not control.uses_crops
    image = CaptionerConfig(modality="image")
    assert image.input_keys == (BATCH_REGIONS,) and image.trace_dim == 14 and image.open_slots
    assert not CaptionerConfig.preset("thesis").grounded


# -------------------------------------------------------------------------------------- forward/backward
@pytest.mark.parametrize(
    ("modality", "backbone", "grounded"), [(*c, g) for c in COMBOS for g in (False, True)]
)
def test_forward_backward_every_parameter_gets_gradient(modality, backbone, grounded):
    torch.manual_seed(0)
    config = small_config(modality=modality, backbone=backbone, grounded=grounded)
    model = CaptionerModel(config)
    model.train()
    batch = make_batch(config)
    loss, scalars = model(batch)
    assert loss.dim() == 0 and torch.isfinite(loss)
    assert math.isclose(scalars["loss"], loss.item()) and 0.0 <= scalars["token_acc"] <= 1.0
    assert scalars["n_tokens"] == sum(len(c.split()) + 1 for c in CAPTIONS)  # words + <eos>
    # untrained: the caption loss is near log(V)
    assert abs(scalars.get("caption_loss", scalars["loss"]) - math.log(config.vocab_size)) < 1.0
    assert ("role_held_object" in scalars) == grounded
    loss.backward()
    without_grad = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert without_grad == []
    if modality == "control":
        assert model.model.image_encoder is None
    if modality == "image":
        assert model.model.joint_encoder is None and model.model.init_from_image is not None


@pytest.mark.parametrize(("modality", "backbone"), COMBOS)
def test_generate_ids_shapes_and_attention(modality, backbone):
    torch.manual_seed(0)
    config = small_config(modality=modality, backbone=backbone, max_len=9)
    model = CaptionerModel(config).eval()
    batch = make_batch(config, B=3)
    for strategy in ("greedy", "beam"):
        out = model.generate_ids(batch, strategy=strategy, beam_size=3, return_attention=True)
        assert out.tokens.dtype == torch.long and out.tokens.shape[0] == 3 and out.tokens.shape[1] <= 8
        assert not ((out.tokens == SOS_ID).any() or (out.tokens[:, 0] == PAD_ID).any())
        assert out.scores.shape == (3,) and (out.scores <= 0).all()
        if modality == "control":
            assert out.image_attention is None
        else:
            assert out.image_attention.shape == (*out.tokens.shape, config.n_regions)
            live = out.tokens != PAD_ID
            torch.testing.assert_close(out.image_attention.sum(-1)[live], torch.ones(int(live.sum())))


def test_batch_errors_name_the_problem():
    config = small_config()
    model = CaptionerModel(config)
    batch = make_batch(config)
    with pytest.raises(KeyError, match=BATCH_REGIONS):
        model({k: v for k, v in batch.items() if k != BATCH_REGIONS})
    with pytest.raises(ValueError, match=BATCH_JOINTS):
        model({**batch, BATCH_JOINTS: batch[BATCH_JOINTS][:, :5]})
    with pytest.raises(ValueError, match="strategy"):
        model.generate_ids(batch, strategy="sample")
    with pytest.raises(RuntimeError, match="vocabulary"):
        model.generate(batch)
    with pytest.raises(ValueError, match="vocab_size"):
        CaptionerModel(dataclasses.replace(config, vocab_size=config.vocab_size + 1), VOCAB)


# --------------------------------------------------------------------------------------------- decoding
def test_beam_size_one_equals_greedy():
    torch.manual_seed(1)
    config = small_config()
    model = CaptionerModel(config).eval()
    batch = make_batch(config, B=6, seed=3)
    greedy = model.generate_ids(batch, strategy="greedy")
    beam = model.generate_ids(batch, strategy="beam", beam_size=1)
    assert torch.equal(greedy.tokens, beam.tokens)
    torch.testing.assert_close(greedy.scores, beam.scores)


def _sequence_log_prob(model, batch, seq):
    memory = model.model.encode(batch)
    hidden, token, total = memory.init_hidden, torch.tensor([SOS_ID]), 0.0
    for t in seq:
        log_probs, hidden, _ = model.step(token, hidden, memory)
        total += log_probs[0, t].item()
        token = torch.tensor([t])
    return total


def test_beam_search_finds_exhaustive_optimum():
    # 2 words + <eos> + <unk> can be generated; 3 steps -> 4 + 16 + 64 candidate sequences.
    torch.manual_seed(4)
    config = small_config(vocab_size=6, max_len=4, dropout=0.0)
    model = CaptionerModel(config).eval()
    generable = [EOS_ID, 3, 4, 5]
    for seed in range(3):
        batch = make_batch(config, B=1, seed=seed)
        candidates = [
            seq
            for n in (1, 2, 3)
            for seq in itertools.product(generable, repeat=n)
            if EOS_ID not in seq[:-1] and (n == 3 or seq[-1] == EOS_ID)
        ]
        scores = {seq: _sequence_log_prob(model, batch, seq) for seq in candidates}
        best = max(scores, key=scores.get)
        out = model.generate_ids(batch, strategy="beam", beam_size=len(candidates))
        got = tuple(t for t in out.tokens[0].tolist() if t != PAD_ID)
        assert got == best
        assert math.isclose(out.scores[0].item(), scores[best], abs_tol=1e-5)
        # a narrow beam never beats the optimum, and the greedy path is one candidate
        narrow = model.generate_ids(batch, strategy="beam", beam_size=2).scores[0].item()
        assert narrow <= scores[best] + 1e-5


def test_beam_attention_belongs_to_the_returned_sentence():
    torch.manual_seed(2)
    config = small_config(max_len=10, dropout=0.0)
    model = CaptionerModel(config).eval()
    batch = make_batch(config, B=3, seed=5)
    out = model.generate_ids(batch, strategy="beam", beam_size=4, return_attention=True)
    memory = model.model.encode(batch)
    hidden, token = memory.init_hidden, torch.full((3,), SOS_ID)
    for t in range(out.tokens.shape[1]):
        _, hidden, weights = model.step(token, hidden, memory)
        live = out.tokens[:, t] != PAD_ID
        torch.testing.assert_close(out.image_attention[live, t], weights[live])
        token = out.tokens[:, t]


def _overfit(config, steps=300, vocab=VOCAB, batch=None):
    torch.manual_seed(0)
    model = CaptionerModel(config, vocab)
    batch = make_batch(config, B=4) if batch is None else batch
    optimizer = model.configure_optimizers(lr=3e-3)
    model.train()
    for step in range(steps):  # noqa: B007 (returned)
        loss, scalars = model(batch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if scalars["loss"] < 0.02:
            break
    return model.eval(), batch, scalars, step


IMAGE_ONLY_GENERATION_BUG = pytest.mark.xfail(
    reason="known bug: the image-only CNN model reaches a teacher-forced loss of 0.016 (0.06 in eval mode) "
    "but greedy and beam decode three of the four examples as the same caption",
    strict=False,
)


@pytest.mark.parametrize(
    ("modality", "backbone"),
    [
        ("both", "efficientnet_lite0"),
        pytest.param("image", "cnn", marks=IMAGE_ONLY_GENERATION_BUG),
        ("control", "cnn"),
    ],
)
@pytest.mark.slow  # a training loop
def test_overfit_four_examples_then_decode_them(modality, backbone):
    # Default width (hidden 256, embedding 256, dropout 0.2); a short joint trace keeps it fast.
    config = CaptionerConfig(
        modality=modality,
        backbone=backbone,
        n_joint_steps=16,
        vocab_size=len(VOCAB),
        image_size=64,
        grounded=False,
    )
    model, batch, scalars, step = _overfit(config)
    assert scalars["loss"] < 0.02, f"loss {scalars['loss']} after {step + 1} steps"
    assert model.generate(batch, strategy="greedy") == CAPTIONS
    assert model.generate(batch, strategy="beam") == CAPTIONS


def test_generate_return_attention_per_word():
    config = small_config()
    model = CaptionerModel(config, VOCAB).eval()
    sentences, attention = model.generate(make_batch(config, B=2), max_len=7, return_attention=True)
    assert len(sentences) == 2 and all(isinstance(s, str) for s in sentences)
    for sentence, weights in zip(sentences, attention, strict=True):
        n_words = len(sentence.split())
        assert weights.shape[1] == config.n_regions
        assert weights.shape[0] in (n_words, n_words + 1)  # + the <eos> step when it was reached


# ----------------------------------------------------------------------------------------- checkpoints
@pytest.mark.parametrize(("modality", "backbone"), [("both", "efficientnet_lite0"), ("image", "cnn")])
def test_save_load_round_trip_is_exact(tmp_path, modality, backbone):
    torch.manual_seed(0)
    config = small_config(modality=modality, backbone=backbone, dropout=0.1)
    model = CaptionerModel(config, VOCAB).eval()
    model.save_pretrained(tmp_path)
    assert {CONFIG_FILE, WEIGHTS_FILE, TOKENIZER_FILE} <= {p.name for p in tmp_path.iterdir()}
    assert (
        not list(tmp_path.glob("*.pt"))
        and not list(tmp_path.glob("*.bin"))
        and not list(tmp_path.glob("*.pkl"))
    )
    saved = json.loads((tmp_path / CONFIG_FILE).read_text())
    assert (
        saved["type"] == "captioner"
        and saved["modality"] == modality
        and saved["cnn_channels"] == [8, 8, 16, 16]
    )

    loaded = CaptionerModel.from_pretrained(tmp_path)
    assert loaded.config == config and loaded.vocab == VOCAB and not loaded.training
    before, after = model.state_dict(), loaded.state_dict()
    assert before.keys() == after.keys()
    for name in before:
        torch.testing.assert_close(after[name], before[name], rtol=0, atol=0, msg=name)
    batch = make_batch(config)
    for strategy in ("greedy", "beam"):
        assert loaded.generate(batch, strategy=strategy) == model.generate(batch, strategy=strategy)
    torch.testing.assert_close(loaded(batch)[0], model(batch)[0], rtol=0, atol=0)


def test_load_foreign_folder_raises(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a robodesc checkpoint"):
        CaptionerModel.from_pretrained(tmp_path)
    CaptionerModel(small_config()).save_pretrained(tmp_path / "ok")
    # a transformers/lerobot-style config.json next to valid weights
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / WEIGHTS_FILE).write_bytes((tmp_path / "ok" / WEIGHTS_FILE).read_bytes())
    (foreign / CONFIG_FILE).write_text(json.dumps({"model_type": "bert", "hidden_size": 32}))
    with pytest.raises(ValueError, match="not a robodesc checkpoint"):
        CaptionerModel.from_pretrained(foreign)
    # ours, but another model type, or fields this version does not know
    config = json.loads((tmp_path / "ok" / CONFIG_FILE).read_text())
    (foreign / CONFIG_FILE).write_text(json.dumps({**config, "type": "m2t"}))
    with pytest.raises(ValueError, match="'m2t'"):
        CaptionerModel.from_pretrained(foreign)
    (foreign / CONFIG_FILE).write_text(json.dumps({**config, "hiden": 64}))
    with pytest.raises(ValueError, match="hiden"):
        CaptionerModel.from_pretrained(foreign)
    # weights of a different shape do not load silently
    CaptionerModel(small_config(hidden=16)).save_pretrained(tmp_path / "narrow")
    (foreign / WEIGHTS_FILE).write_bytes((tmp_path / "narrow" / WEIGHTS_FILE).read_bytes())
    (foreign / CONFIG_FILE).write_text(json.dumps(config))
    with pytest.raises(RuntimeError):
        CaptionerModel.from_pretrained(foreign)


# ---------------------------------------------------------------------------------- stochastic forward
def test_stochastic_forward_shapes_and_variance():
    torch.manual_seed(0)
    config = small_config(dropout=0.3, max_len=8)
    model = CaptionerModel(config, VOCAB).eval()
    batch = make_batch(config, B=3)
    out = model.stochastic_forward(batch, n_passes=50, max_rows=64)
    greedy = model.generate_ids(batch)
    assert torch.equal(out.tokens, greedy.tokens) and not model.training
    assert out.mean_prob.shape == out.var_prob.shape == out.mask.shape == out.tokens.shape
    assert torch.equal(out.mask, out.tokens != PAD_ID)
    assert ((out.mean_prob > 0) & (out.mean_prob <= 1))[out.mask].all() and (
        out.mean_prob[~out.mask] == 0
    ).all()
    assert (out.var_prob[out.mask] > 0).all()  # dropout on: passes disagree
    assert out.sentences == VOCAB.decode_batch(out.tokens.tolist())


def test_stochastic_forward_without_dropout_has_zero_variance():
    torch.manual_seed(0)
    config = small_config(dropout=0.0, max_len=8)
    model = CaptionerModel(config).eval()
    batch = make_batch(config, B=2)
    out = model.stochastic_forward(batch, n_passes=20, max_rows=16)
    assert out.var_prob.abs().max().item() < 1e-12
    # and the probabilities are those of the deterministic model
    inputs = torch.cat([torch.full((2, 1), SOS_ID), out.tokens[:, :-1]], 1)
    probs = model.model.teacher_forced_logits(inputs, model.model.encode(batch)).softmax(-1)
    expected = probs.gather(-1, out.tokens[..., None]).squeeze(-1) * out.mask
    torch.testing.assert_close(out.mean_prob, expected, rtol=1e-5, atol=1e-6)


def test_mc_dropout_switches_only_dropout_and_restores():
    model = CaptionerModel(small_config(backbone="cnn")).train()
    with model.mc_dropout():
        states = {type(m).__name__: m.training for m in model.modules()}
        assert states["Dropout"] and not states["GRUCell"] and not states["GroupNorm"]
    assert all(m.training for m in model.modules())


# ------------------------------------------------------------------------------------------- optimizer
def test_configure_optimizers_groups():
    model = CaptionerModel(small_config(backbone="cnn"))
    optimizer = model.configure_optimizers(lr=1e-3, weight_decay=0.1)
    decay, no_decay = optimizer.param_groups
    assert decay["weight_decay"] == 0.1 and no_decay["weight_decay"] == 0.0
    assert all(p.dim() >= 2 for p in decay["params"]) and all(p.dim() < 2 for p in no_decay["params"])
    ids = {id(p) for g in optimizer.param_groups for p in g["params"]}
    assert ids == {id(p) for p in model.parameters()} and len(ids) == len(decay["params"]) + len(
        no_decay["params"]
    )


# -------------------------------------------------------------------------------------- joint statistics
def test_joint_normalizer_standardises_each_step_and_joint():
    from robodesc.models.normalize import MIN_STD, JointNormalizer

    g = torch.Generator().manual_seed(0)
    traces = 3.0 + 0.5 * torch.randn(200, 8, 14, generator=g)
    traces[:, :, 6] = 0.2  # a channel that never moves
    norm = JointNormalizer(8, 14)
    torch.testing.assert_close(norm(traces), traces)  # identity before fit
    norm.fit(traces)
    out = norm(traces)
    moving = [d for d in range(14) if d != 6]
    torch.testing.assert_close(out[..., moving].mean(0), torch.zeros(8, 13), atol=1e-5, rtol=0)
    torch.testing.assert_close(out[..., moving].std(0, unbiased=False), torch.ones(8, 13), atol=1e-4, rtol=0)
    assert torch.all(norm.std[:, 6] == MIN_STD)  # not divided by ~0
    with pytest.raises(ValueError, match=r"\(N >= 1, 8, 14\)"):
        norm.fit(torch.zeros(5, 9, 14))


@pytest.mark.parametrize("modality", ["both", "control"])
def test_joint_statistics_travel_with_the_checkpoint(tmp_path, modality):
    config = small_config(modality=modality)
    model = CaptionerModel(config, VOCAB).eval()
    traces = 2.0 + torch.randn(50, config.n_joint_steps, config.joint_dim)
    model.fit_data_statistics(SimpleNamespace(joint_traces=lambda: traces))
    model.save_pretrained(tmp_path)
    loaded = CaptionerModel.from_pretrained(tmp_path)
    torch.testing.assert_close(loaded.model.joint_encoder.norm.mean, traces.mean(0))
    batch = make_batch(config)
    assert loaded.generate(batch) == model.generate(batch)
    image_only = CaptionerModel(small_config(modality="image"), VOCAB)
    before = {k: v.clone() for k, v in image_only.state_dict().items()}
    image_only.fit_data_statistics(SimpleNamespace(joint_traces=lambda: traces))  # nothing to fit
    assert all(torch.equal(before[k], v) for k, v in image_only.state_dict().items())


@pytest.mark.slow  # a training loop
def test_grounded_model_writes_open_slots_and_fills_them_with_its_roles():
    from dataset_builder.language import generate, parse
    from dataset_builder.language.roles import delexicalize

    sentences = [generate(t, seed=0).canonical for t in CAPTION_TAGS]
    opened = [delexicalize(s, t) for s, t in zip(sentences, CAPTION_TAGS, strict=True)]
    vocab = Vocabulary.build(opened)
    assert "<object>" in vocab and "mug" not in vocab  # values never enter the decoder's vocabulary
    config = CaptionerConfig(n_joint_steps=16, vocab_size=len(vocab), hidden=64, embed_dim=32, dropout=0.0)
    batch = make_batch(config, B=4)
    batch[BATCH_TOKENS] = torch.tensor([vocab.encode(o, config.max_len) for o in opened])
    model, batch, scalars, step = _overfit(config, steps=400, vocab=vocab, batch=batch)
    assert scalars["caption_loss"] < 0.05 and scalars["role_loss"] < 0.05, scalars
    assert model.generate(batch, strategy="beam") == [s.rstrip(".") for s in sentences]  # no punctuation
    assert [parse(s) for s in model.generate(batch)] == CAPTION_TAGS
    assert model.predict_tags(batch) == CAPTION_TAGS


def test_relighting_changes_training_crops_only():
    config = small_config(grounded=True, dropout=0.0)
    model = CaptionerModel(config)
    batch = make_batch(config, B=3)
    model.eval()
    memory = model.model.encode(batch)
    first, again = (model.model.role_logits(batch, memory) for _ in range(2))
    assert all(torch.equal(first[r], again[r]) for r in first)  # evaluation: the frames as recorded
    model.train()  # no dropout anywhere (dropout=0): only the light differs between the two calls
    lit, relit = (model.model.role_logits(batch, memory) for _ in range(2))
    assert not torch.allclose(lit["held_color"], relit["held_color"])
    assert torch.allclose(lit["agent"], relit["agent"])  # the trace roles see no crop


def test_nothing_forbids_a_held_object_never_seen_with_the_task():
    # No class, mask or word ties (exchange, glass) to what training held together: the held-object head
    # is shared by every task, its values are the schema's, and its words fill the sentence's open slot.
    from dataset_builder.language import parse
    from dataset_builder.language.roles import role_values

    vocab = Vocabulary.build(["the <agent1> robot handed the <color> <object> to the <agent2> robot"])
    config = small_config(grounded=True, vocab_size=len(vocab), dropout=0.0)
    model = CaptionerModel(config, vocab).eval()
    heads = model.model.roles.heads
    with torch.no_grad():
        for role, value in (("action", "exchange"), ("held_object", "glass"), ("held_color", "orange")):
            heads[role].bias.zero_()
            heads[role].weight.zero_()
            heads[role].bias[role_values(role).index(value)] = 10.0
    batch = make_batch(config, B=1)
    opened = "the <agent1> robot handed the <color> <object> to the <agent2> robot"
    sentence = model.finish_sentences([opened], batch)[0]
    tags = parse(sentence)
    assert tags["action"] == "exchange" and tags["object"] == "glass" and tags["color"] == "orange", sentence
    assert model.predict_tags(batch)[0]["object"] == "glass"


@pytest.mark.parametrize("shape", [(2, 3, 8, 8), (1, 4, 7, 9), (3, 5, 6)])
def test_pair_max_pool_equals_max_pool_2d(shape):
    from torch import nn

    from robodesc.models.captioner.blocks import PairMaxPool, pair_max_pools

    x = torch.randn(*shape)
    x.view(-1)[3] = float("nan")
    pools = nn.Sequential(nn.MaxPool2d(2), nn.MaxPool2d(3), nn.MaxPool2d(2, ceil_mode=True))
    pair_max_pools(pools)
    assert [type(m) for m in pools] == [PairMaxPool, nn.MaxPool2d, nn.MaxPool2d]
    with torch.no_grad():
        torch.testing.assert_close(pools[0](x), nn.MaxPool2d(2)(x), rtol=0, atol=0, equal_nan=True)
    y = x.nan_to_num().requires_grad_()
    pools[0](y).sum().backward()  # with a gradient: max_pool2d's own backward
    z = x.nan_to_num().requires_grad_()
    nn.MaxPool2d(2)(z).sum().backward()
    assert torch.equal(y.grad, z.grad)


def test_the_captioner_pools_its_crops_by_pair_max():
    from robodesc.models.captioner.blocks import PairMaxPool

    model = CaptionerModel(small_config(grounded=True))
    assert any(isinstance(m, PairMaxPool) for m in model.modules())
