"""The Meshed-Memory Transformer baseline: config, shapes, masks, decoding, overfitting, checkpoints, CLI."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch
from tag_examples import CAPTIONS
from torch.nn import functional as F  # noqa: N812

from robodesc.constants import BATCH_JOINTS, BATCH_REGIONS, BATCH_TOKENS, CONFIG_FILE
from robodesc.data import DataNeeds
from robodesc.data.vocab import PAD_ID, SOS_ID, Vocabulary
from robodesc.models import MODELS, ModelConfig, make_model
from robodesc.models.captioner import CaptionerModel
from robodesc.models.decoding import beam_search, greedy_search
from robodesc.models.m2t import M2TConfig, M2TModality, M2TModel

torch.set_num_threads(1)

VOCAB = Vocabulary.build(CAPTIONS)


def small_config(**overrides) -> M2TConfig:
    values = {
        "d_model": 32,
        "n_heads": 4,
        "d_ff": 64,
        "n_layers": 2,
        "n_memory": 5,
        "n_joint_steps": 8,
        "vocab_size": len(VOCAB),
    }
    return M2TConfig(**{**values, **overrides})


def make_batch(config: M2TConfig, B: int = 4, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    captions = [CAPTIONS[i % len(CAPTIONS)] for i in range(B)]
    return {
        BATCH_REGIONS: torch.rand(B, config.n_regions, config.feature_dim, generator=g),
        BATCH_JOINTS: torch.randn(B, config.n_joint_steps, config.joint_dim, generator=g),
        BATCH_TOKENS: torch.tensor([VOCAB.encode(c, config.max_len, truncate=True) for c in captions]),
    }


def seeded_model(config: M2TConfig, seed: int = 0) -> M2TModel:
    torch.manual_seed(seed)
    return M2TModel(config, VOCAB).eval()


# ------------------------------------------------------------------------------------------------ config
def test_registered_and_presets():
    assert MODELS["m2t"] == (M2TConfig, M2TModel)
    assert M2TConfig().type == "m2t"
    thesis = M2TConfig.preset("thesis")
    assert (thesis.d_model, thesis.n_layers, thesis.n_heads, thesis.d_ff, thesis.n_memory) == (
        512,
        3,
        8,
        2048,
        40,
    )
    assert (thesis.d_head, thesis.beam_size, thesis.n_joint_steps) == (64, 5, 270)
    assert M2TConfig.preset("cpu") == M2TConfig() and M2TConfig().n_memory == 40
    # The paper's size: ~27.5M parameters at d=512, N=3, m=40 (notes §2); a 90-word vocabulary here.
    assert 25e6 < make_model(M2TConfig.preset("thesis", vocab_size=94)).num_parameters() < 30e6
    with pytest.raises(ValueError, match="`name`"):
        M2TConfig.preset("huge")


def test_config_parses_from_cli_with_draccus():
    import draccus

    @dataclasses.dataclass
    class TrainLike:
        model: ModelConfig = dataclasses.field(default_factory=M2TConfig)

    args = ["--model.type=m2t", "--model.d_model=64", "--model.modality=both", "--model.n_layers=3"]
    parsed = draccus.parse(TrainLike, args=args).model
    assert parsed == M2TConfig(d_model=64, modality="both", n_layers=3)
    assert isinstance(parsed.modality, M2TModality)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("modality", "control"),
        ("d_model", 0),
        ("n_heads", 3),
        ("n_memory", 0),
        ("dropout", 1.0),
        ("max_len", 2),
    ],
)
def test_config_bad_values_raise(field, value):
    with pytest.raises(ValueError, match=f"`{field}`"):
        M2TConfig(**{field: value})


@pytest.mark.parametrize(
    ("modality", "keys"), [("image", (BATCH_REGIONS,)), ("both", (BATCH_REGIONS, BATCH_JOINTS))]
)
def test_config_declares_data_needs(modality, keys):
    config = M2TConfig(modality=modality, n_joint_steps=16)
    assert config.input_keys == keys and config.train_keys == (*keys, BATCH_TOKENS)
    needs = DataNeeds.of(config)
    assert (needs.keys, needs.n_joint_steps, needs.region_image_size) == (keys, 16, 160)


# ------------------------------------------------------------------------------------------------ shapes
@pytest.mark.parametrize("modality", ["image", "both"])
def test_forward_backward_every_parameter_gets_gradient(modality):
    config = small_config(modality=modality)
    model = seeded_model(config).train()
    loss, scalars = model(make_batch(config))
    loss.backward()
    assert loss.ndim == 0 and scalars["n_tokens"] == sum(len(c.split()) + 1 for c in CAPTIONS)
    no_grad = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert no_grad == []  # memory slots and gates included


@pytest.mark.parametrize("modality", ["image", "both"])
def test_encoder_memory_and_generation_shapes(modality):
    config = small_config(modality=modality)
    model, batch = seeded_model(config), make_batch(config, B=3)
    memory = model.model.encode(batch)
    N = config.n_regions + (config.n_joint_steps if modality == "both" else 0)
    shape = (3, config.n_layers, config.n_layers, config.n_heads, N, config.d_head)
    assert memory.keys.shape == memory.values.shape == shape
    assert memory.mask.shape == (3, 1, 1, N) and bool(memory.mask.all())
    for strategy in ("greedy", "beam"):
        out = model.generate_ids(batch, strategy=strategy, max_len=10)
        assert out.tokens.shape[0] == 3 and out.tokens.shape[1] <= 9 and out.scores.shape == (3,)
        assert out.image_attention is None
        assert not ((out.tokens == SOS_ID) | (out.tokens[:, :1] == PAD_ID)).any()
    assert len(model.generate(batch, strategy="beam")) == 3


def test_batch_errors_name_the_problem():
    config = small_config(modality="both")
    model, batch = seeded_model(config), make_batch(config)
    with pytest.raises(KeyError, match=BATCH_JOINTS):
        model({k: v for k, v in batch.items() if k != BATCH_JOINTS})
    with pytest.raises(ValueError, match=f"`{BATCH_REGIONS}` must be"):
        model({**batch, BATCH_REGIONS: batch[BATCH_REGIONS][:, :10]})
    with pytest.raises(ValueError, match="`strategy`"):
        model.generate_ids(batch, strategy="sample")


# ------------------------------------------------------------------------------------------------- masks
def test_zero_padded_regions_are_masked_out():
    """A model fed 4 real + 4 all-zero regions must equal the same weights fed only the 4 real regions."""
    padded_cfg = small_config(n_images=2, region_grid=2)  # 8 regions
    real_cfg = small_config(n_images=1, region_grid=2)  # 4 regions; no parameter depends on the count
    padded, real = seeded_model(padded_cfg), M2TModel(real_cfg, VOCAB).eval()
    real.load_state_dict(padded.state_dict())
    batch = make_batch(padded_cfg)
    regions = batch[BATCH_REGIONS].clone()
    regions[:, 4:] = 0.0
    inputs = batch[BATCH_TOKENS][:, :-1]
    with torch.no_grad():
        a = padded.teacher_forced_logits({BATCH_REGIONS: regions}, inputs)
        b = real.teacher_forced_logits({BATCH_REGIONS: regions[:, :4]}, inputs)
        unmasked = padded.teacher_forced_logits({BATCH_REGIONS: regions + 1e-3 * (regions == 0)}, inputs)
    assert padded.model.encode({BATCH_REGIONS: regions}).mask[:, 0, 0].sum(dim=1).tolist() == [4] * 4
    torch.testing.assert_close(a, b, rtol=0, atol=1e-5)
    assert (a - unmasked).abs().max() > 1e-3  # the check above would notice unmasked zero regions


def test_trailing_padding_does_not_change_loss_or_real_positions():
    config = small_config()
    model, batch = seeded_model(config), make_batch(config)
    longer = {**batch, BATCH_TOKENS: F.pad(batch[BATCH_TOKENS], (0, 5), value=PAD_ID)}
    torch.testing.assert_close(model(batch)[0], model(longer)[0], rtol=0, atol=1e-6)
    # Causality: a later token never changes earlier logits.
    inputs = batch[BATCH_TOKENS][:, :12].clone()
    changed = inputs.clone()
    changed[:, 8:] = 5
    with torch.no_grad():
        a, b = (model.teacher_forced_logits(batch, x) for x in (inputs, changed))
    torch.testing.assert_close(a[:, :8], b[:, :8], rtol=0, atol=1e-5)
    assert (a[:, 8:] - b[:, 8:]).abs().max() > 1e-4


# ---------------------------------------------------------------------------------------------- decoding
@pytest.mark.parametrize("modality", ["image", "both"])
def test_beam_size_one_equals_greedy(modality):
    config = small_config(modality=modality)
    model, batch = seeded_model(config, seed=1), make_batch(config, B=6)
    greedy = model.generate_ids(batch, strategy="greedy")
    beam = model.generate_ids(batch, strategy="beam", beam_size=1)
    assert torch.equal(greedy.tokens, beam.tokens)
    torch.testing.assert_close(greedy.scores, beam.scores, rtol=0, atol=1e-5)


def _full_recompute(model: M2TModel, memory):
    """A step that re-runs the whole decoder over the prefix (no cache): the reference for the cache."""

    def step(tokens, history):
        history = torch.cat([history, tokens[:, None]], dim=1)  # (N, t)
        logits = model.model.decode(history, memory)[0][:, -1].float()  # (N, V)
        logits[:, [PAD_ID, SOS_ID]] = float("-inf")
        return logits.log_softmax(-1), history, None

    return step


def test_incremental_decoding_equals_full_recompute():
    config = small_config(modality="both")
    model, batch = seeded_model(config, seed=2), make_batch(config, B=3)
    batch[BATCH_REGIONS][1, 30:] = 0.0  # one example with padded regions
    K, n_steps = 5, config.max_len - 1
    with torch.no_grad():
        memory = model.model.encode(batch)
        # Step logits: cached one-position steps == the last position of a full causal pass.
        inputs = batch[BATCH_TOKENS][:, :10]
        full = model.model.decode(inputs, memory)[0]
        cache, steps = model.model.empty_cache(3, inputs.device), []
        for t in range(10):
            logits, cache = model.model.decode(inputs[:, t : t + 1], memory, cache)
            steps.append(logits[:, 0])
        torch.testing.assert_close(torch.stack(steps, 1), full, rtol=0, atol=1e-5)
        empty = torch.zeros(3, 0, dtype=torch.long)
        ref_greedy = greedy_search(_full_recompute(model, memory), empty, 3, n_steps, inputs.device)
        beams = memory.repeat_interleave(K)
        ref_beam = beam_search(
            _full_recompute(model, beams),
            torch.zeros(3 * K, 0, dtype=torch.long),
            reorder=lambda h, index: h.index_select(0, index),
            batch_size=3,
            beam_size=K,
            n_steps=n_steps,
            device=inputs.device,
        )
    greedy = model.generate_ids(batch, strategy="greedy")
    beam = model.generate_ids(batch, strategy="beam", beam_size=K)
    assert torch.equal(greedy.tokens, ref_greedy.tokens) and torch.equal(beam.tokens, ref_beam.tokens)
    torch.testing.assert_close(beam.scores, ref_beam.scores, rtol=0, atol=1e-4)
    assert bool((beam.scores >= greedy.scores - 1e-5).all())  # the beam keeps the greedy path alive


@pytest.mark.parametrize("modality", ["image", "both"])
@pytest.mark.slow  # a training loop
def test_overfit_four_examples_then_decode_them(modality):
    config = small_config(modality=modality, d_model=64, d_ff=128, dropout=0.1)
    torch.manual_seed(0)
    model = M2TModel(config, VOCAB)
    batch = make_batch(config)
    optimizer = model.configure_optimizers(lr=3e-3)
    steps = 0
    while steps < 300:
        steps += 1
        model.train()
        loss, scalars = model(batch)
        loss.backward()
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
        if scalars["loss"] < 0.01:
            break
    assert steps > 1
    model.eval()
    assert scalars["loss"] < 0.05, f"loss {scalars['loss']} after {steps} steps"
    assert model.generate(batch, strategy="greedy") == CAPTIONS
    assert model.generate(batch, strategy="beam") == CAPTIONS


# ------------------------------------------------------------------------------------------- checkpoints
@pytest.mark.parametrize("modality", ["image", "both"])
def test_save_load_round_trip_is_exact(tmp_path, modality):
    config = small_config(modality=modality)
    model, batch = seeded_model(config, seed=3), make_batch(config)
    model.save_pretrained(tmp_path / "ckpt")
    saved = json.loads((tmp_path / "ckpt" / CONFIG_FILE).read_text())
    assert saved["type"] == "m2t" and saved["modality"] == modality and saved["n_memory"] == 5
    loaded = M2TModel.from_pretrained(tmp_path / "ckpt")
    assert loaded.config == config and loaded.vocab == VOCAB and not loaded.training
    a, b = model.state_dict(), loaded.state_dict()
    assert a.keys() == b.keys() and "model.positions" not in a  # the fixed table is rebuilt, not stored
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)
    assert loaded.generate(batch, strategy="beam") == model.generate(batch, strategy="beam")
    with pytest.raises(ValueError, match="holds a 'm2t' model, not a 'captioner' model"):
        CaptionerModel.from_pretrained(tmp_path / "ckpt")


def test_stochastic_forward_variance_comes_from_dropout():
    config = small_config(dropout=0.3)
    model, batch = seeded_model(config), make_batch(config, B=2)
    out = model.stochastic_forward(batch, n_passes=16)
    assert out.mean_prob.shape == out.var_prob.shape == out.tokens.shape == out.mask.shape
    assert float(out.var_prob[out.mask].max()) > 0.0 and not model.training
    assert out.sentences == model.generate(batch)
    still = seeded_model(small_config(dropout=0.0))
    assert float(still.stochastic_forward(batch, n_passes=4).var_prob.max()) == 0.0


# -------------------------------------------------------------------------------------- train / evaluate
@pytest.mark.slow  # a training loop
def test_train_and_evaluate_cli_run_the_m2t(recorded, tmp_path):
    from robodesc.evaluate import main as evaluate_main
    from robodesc.train import main as train_main

    out = tmp_path / "run"
    args = [
        f"--dataset.root={recorded.train}",
        f"--val_dataset.root={recorded.test}",
        f"--output_dir={out}",
        "--model.type=m2t",
        "--model.modality=both",
        "--model.d_model=32",
        "--model.n_heads=4",
        "--model.d_ff=64",
        "--model.n_joint_steps=16",
        "--steps=3",
        "--batch_size=4",
        "--warmup_steps=1",
        "--eval_every=3",
        "--save_every=3",
        "--progress=false",
        "--device=cpu",
    ]
    assert train_main(args) == 0
    loaded = M2TModel.from_pretrained(out / "checkpoints" / "last")
    assert loaded.config.modality == "both" and loaded.config.n_joint_steps == 16
    assert (
        json.loads((out / "checkpoints" / "last" / "train_config.json").read_text())["model"]["type"] == "m2t"
    )
    ev = tmp_path / "eval"
    rc = evaluate_main(
        [
            f"--checkpoint={out}",
            f"--dataset.root={recorded.test}",
            f"--output_dir={ev}",
            "--caption_metrics=false",
            "--n_passes=3",
            "--progress=false",
        ]
    )
    assert rc == 0
    results = json.loads((ev / "results.json").read_text())
    assert results["model"] == "m2t (both, d=32)" and results["beam_size"] == 5 and results["n_episodes"] == 2
    assert "word_variance" in results["figures"] and not any(
        k.startswith("attention_") for k in results["figures"]
    )
    assert "| m2t (both, d=32) |" in (ev / "results.md").read_text()
