"""The grounded captioner names failures: outcome, failure phase and result heads, trained on a tiny batch.

A recording with failures (`--failure_rate`) makes `for_training_data` add the outcome roles; without
one the model has exactly the heads it had (checkpoints of such data load as before).
"""

from __future__ import annotations

import json

import pytest
import torch
from tag_examples import CAPTION_TAGS
from test_models_captioner import _overfit, make_batch

from dataset_builder.language import generate, parse
from dataset_builder.language.roles import OUTCOME_ROLES, delexicalize
from robodesc.constants import BATCH_ROLES, BATCH_TOKENS
from robodesc.data.dataset import role_targets
from robodesc.data.vocab import Vocabulary
from robodesc.models.captioner import CaptionerConfig, CaptionerModel

DROPPED = {**CAPTION_TAGS[0], "outcome": "failed", "failure": "carry", "result": "dropped"}
SPILLED = {k: v for k, v in CAPTION_TAGS[3].items() if k != "quantity"} | {
    "outcome": "failed", "failure": "pour", "result": "spilled",
}  # fmt: skip
EPISODES = [DROPPED, CAPTION_TAGS[1], CAPTION_TAGS[2], SPILLED]


def test_outcome_heads_come_with_failures_in_the_training_data():
    vocab = Vocabulary.build(["a b"])
    base = CaptionerConfig(vocab_size=len(vocab))
    plain = base.for_training_data(len(vocab), [json.dumps(t) for t in CAPTION_TAGS])
    with_failures = base.for_training_data(len(vocab), [json.dumps(t) for t in EPISODES])
    assert with_failures.outcome_roles and not plain.outcome_roles
    outcome = {r.value for r in OUTCOME_ROLES}
    assert outcome <= set(CaptionerModel(with_failures, vocab).model.roles.heads)
    assert not outcome & set(CaptionerModel(plain, vocab).model.roles.heads)


@pytest.mark.slow  # a training loop
def test_a_tiny_grounded_model_learns_to_say_what_failed():
    sentences = [generate(t, seed=0).canonical for t in EPISODES]
    opened = [delexicalize(s, t) for s, t in zip(sentences, EPISODES, strict=True)]
    assert "<fail>" in opened[0] and "dropped" not in opened[0]  # the clause is a slot the heads fill
    vocab = Vocabulary.build(opened)
    config = CaptionerConfig(n_joint_steps=16, vocab_size=len(vocab), hidden=64, embed_dim=32, dropout=0.0)
    config = config.for_training_data(len(vocab), [json.dumps(t) for t in EPISODES])
    batch = make_batch(config, B=4)
    batch[BATCH_TOKENS] = torch.tensor([vocab.encode(o, config.max_len) for o in opened])
    batch[BATCH_ROLES] = torch.stack([role_targets(json.dumps(t)) for t in EPISODES])
    model, batch, scalars, _ = _overfit(config, steps=400, vocab=vocab, batch=batch)
    assert scalars["role_loss"] < 0.05 and "role_outcome" in scalars and "role_failure" in scalars, scalars
    assert model.generate(batch, strategy="beam") == [s.rstrip(".") for s in sentences]
    assert [parse(s) for s in model.generate(batch)] == EPISODES
    assert model.predict_tags(batch) == EPISODES
