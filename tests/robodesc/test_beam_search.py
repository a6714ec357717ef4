"""The batched beam search (all beams of a batch in one tensor step) equals a per-hypothesis reference."""

from __future__ import annotations

import math

import pytest
import torch

from robodesc.constants import BATCH_JOINTS, BATCH_REGIONS
from robodesc.data.vocab import EOS_ID, PAD_ID, SOS_ID
from robodesc.models.decoding import beam_search

torch.set_num_threads(1)


def reference_beam(step, state, beam_size: int, n_steps: int) -> tuple[list[int], float]:
    """Textbook beam search of ONE example, one hypothesis at a time (state: that example's row, (1, ...)).

    Finished hypotheses are carried at their score; the best K of all extensions survive each step.
    """
    hyps = [([], 0.0, state, False)]  # (tokens, score, state, finished)
    for _ in range(n_steps):
        candidates = []
        for tokens, score, st, finished in hyps:
            if finished:
                candidates.append((tokens + [PAD_ID], score, st, True))
                continue
            prev = torch.tensor([tokens[-1] if tokens else SOS_ID])
            log_probs, new_state, _ = step(prev, st)
            for v, lp in enumerate(log_probs[0].tolist()):
                if math.isfinite(lp):
                    candidates.append((tokens + [v], score + lp, new_state, v == EOS_ID))
        candidates.sort(key=lambda c: -c[1])
        hyps = candidates[:beam_size]
    best = max(hyps, key=lambda h: h[1])
    return best[0], best[1]


def strip(tokens: list[int]) -> list[int]:
    while tokens and tokens[-1] == PAD_ID:
        tokens = tokens[:-1]
    return tokens


def random_step(vocab: int, hidden: int, seed: int, eos_bias: float):
    """A random recurrent decoder: state (N, H), log-probs over ``vocab`` with <pad> and <sos> excluded."""
    g = torch.Generator().manual_seed(seed)
    emb = torch.randn(vocab, hidden, generator=g)
    w = torch.randn(hidden, hidden, generator=g) / hidden**0.5
    out = torch.randn(hidden, vocab, generator=g) * 2.0
    bias = torch.zeros(vocab)
    bias[EOS_ID] = eos_bias

    def step(tokens, state):
        state = torch.tanh(state @ w + emb[tokens])
        logits = state @ out + bias
        logits[:, [PAD_ID, SOS_ID]] = float("-inf")
        return logits.log_softmax(-1), state, None

    return step


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("beam_size", [1, 3, 5])
def test_batched_beam_equals_the_reference_on_random_decoders(seed, beam_size):
    B, V, H, n_steps = 4, 12, 8, 9
    step = random_step(V, H, seed, eos_bias=float(seed % 3))  # some stop early, some run to the limit
    state = torch.randn(B, H, generator=torch.Generator().manual_seed(100 + seed))
    out = beam_search(step, state.repeat_interleave(beam_size, 0), lambda s, i: s.index_select(0, i),
                      B, beam_size, n_steps, torch.device("cpu"))  # fmt: skip
    for b in range(B):
        tokens, score = reference_beam(step, state[b : b + 1], beam_size, n_steps)
        assert strip(out.tokens[b].tolist()) == strip(tokens), (seed, beam_size, b)
        assert out.scores[b].item() == pytest.approx(score, abs=1e-4)


def test_batched_beam_equals_the_reference_on_a_random_captioner():
    from robodesc.data.vocab import Vocabulary
    from robodesc.models.captioner import CaptionerConfig, CaptionerModel

    torch.manual_seed(0)
    vocab = Vocabulary.build(["the left robot took the red mug from the table", "a right arm poured it"])
    cfg = CaptionerConfig(n_joint_steps=8, vocab_size=len(vocab), hidden=16, embed_dim=8, grounded=False,
                          max_len=8)  # fmt: skip
    model = CaptionerModel(cfg, vocab).eval()
    regions = torch.rand(3, cfg.n_regions, cfg.feature_dim)
    batch = {BATCH_REGIONS: regions, BATCH_JOINTS: torch.randn(3, 8, 14)}
    out = model.generate_ids(batch, strategy="beam", beam_size=4)
    memory = model.encode_for_decoding(batch, frozenset())
    for b in range(3):
        one = memory.repeat_interleave(1)
        for name, value in vars(one).items():
            setattr(one, name, None if value is None else value[b : b + 1])
        tokens, score = reference_beam(lambda t, s, m=one: model.step(t, s, m), one.init_hidden, 4, 7)
        assert strip(out.tokens[b].tolist()) == strip(tokens)
        assert out.scores[b].item() == pytest.approx(score, abs=1e-4)


def _random_captioner(hidden: int, seed: int):
    from robodesc.data.vocab import Vocabulary
    from robodesc.models.captioner import CaptionerConfig, CaptionerModel

    torch.manual_seed(seed)
    vocab = Vocabulary.build(["the left robot took the red mug from the table", "a right arm poured it"])
    cfg = CaptionerConfig(n_joint_steps=8, vocab_size=len(vocab), hidden=hidden, embed_dim=8, grounded=False,
                          max_len=10)  # fmt: skip
    model = CaptionerModel(cfg, vocab).eval()
    batch = {
        BATCH_REGIONS: torch.rand(6, cfg.n_regions, cfg.feature_dim),
        BATCH_JOINTS: torch.randn(6, 8, 14),
    }
    return model, batch


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("beam_size", [1, 2, 5])
def test_live_rows_give_the_same_bits_as_every_row(seed, beam_size):
    """The captioner's beam step computes its attention only at the rows that matter: same ids and bits."""
    model, batch = _random_captioner(hidden=32, seed=seed)
    memory = model.encode_for_decoding(batch, frozenset())
    beams = memory.repeat_interleave(beam_size)
    with torch.no_grad():
        every = beam_search(lambda t, s: model.step(t, s, beams), beams.init_hidden,
                            lambda s, i: s.index_select(0, i), 6, beam_size, 9, torch.device("cpu"),
                            keep_attention=True)  # fmt: skip
    live = model.generate_ids(batch, strategy="beam", beam_size=beam_size, max_len=10, return_attention=True)
    assert model.steps_on_live_rows
    assert torch.equal(live.tokens, every.tokens)
    assert torch.equal(live.scores, every.scores)  # bit for bit, not approximately
    assert torch.equal(live.image_attention, every.image_attention)


def test_live_sum_without_shared_states_computes_every_live_row():
    """Rows said to share a parent whose states differ are each computed (the copy is only a shortcut)."""
    from robodesc.models.captioner.blocks import AdditiveAttention
    from robodesc.models.decoding import StepRows

    torch.manual_seed(0)
    attention = AdditiveAttention(32)
    query, keys, values = torch.randn(6, 32), torch.randn(6, 5, 32), torch.randn(6, 5, 32)
    keep = torch.tensor([True, True, False, True, True, True])
    rows = StepRows.of(torch.tensor([0, 0, 2, 3, 3, 5]), keep, torch.zeros(2, dtype=torch.bool), {})
    assert rows.dups == [1, 4]  # said to share a parent with rows 0 and 3
    with torch.no_grad():
        context, weights = attention(query, keys, values, rows)
        ref_context, ref_weights = attention(query, keys, values)
    assert torch.equal(context[keep], ref_context[keep]) and torch.equal(weights[keep], ref_weights[keep])
