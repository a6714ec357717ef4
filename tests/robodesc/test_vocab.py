import json

import pytest

from robodesc.data.vocab import EOS_ID, PAD_ID, SOS_ID, UNK_ID, Vocabulary, tokenize

CAPTIONS = [
    "The left robot took the red mug from the front of the table.",
    "The blue mug was handed to the right robot!",
    "A jar lid was turned by the right robot's gripper",
]


def test_tokenize_lowercases_and_drops_punctuation():
    assert tokenize("The Left robot, took: the RED mug.") == [
        "the",
        "left",
        "robot",
        "took",
        "the",
        "red",
        "mug",
    ]
    assert tokenize("the right robot's gripper") == ["the", "right", "robot's", "gripper"]


def test_build_is_deterministic_and_frequency_ordered():
    vocab = Vocabulary.build(CAPTIONS)
    assert vocab == Vocabulary.build(list(reversed(CAPTIONS)))
    assert vocab.words[0] == "the"  # most frequent word gets the first ordinary id
    assert [vocab.word_of(i) for i in (PAD_ID, SOS_ID, EOS_ID, UNK_ID)] == [
        "<pad>",
        "<sos>",
        "<eos>",
        "<unk>",
    ]
    assert len(vocab) == 4 + len({w for c in CAPTIONS for w in tokenize(c)})


def test_min_freq_maps_rare_words_to_unk():
    vocab = Vocabulary.build(CAPTIONS, min_freq=2)
    assert "jar" not in vocab and "robot" in vocab
    assert vocab.encode("the jar", max_len=5) == [SOS_ID, vocab.id_of("the"), UNK_ID, EOS_ID, PAD_ID]
    assert vocab.decode(vocab.encode("the jar", max_len=5)) == "the <unk>"


def test_encode_decode_round_trip():
    vocab = Vocabulary.build(CAPTIONS)
    ids = vocab.encode(CAPTIONS[0], max_len=27)
    assert len(ids) == 27 and ids[0] == SOS_ID and ids[14] == EOS_ID and set(ids[15:]) == {PAD_ID}
    assert vocab.decode(ids) == "the left robot took the red mug from the front of the table"
    # decoding stops at <eos> even if ids follow
    assert vocab.decode([SOS_ID, vocab.id_of("red"), EOS_ID, vocab.id_of("mug")]) == "red"


def test_encode_too_long_raises_unless_truncated():
    vocab = Vocabulary.build(CAPTIONS)
    with pytest.raises(ValueError, match="max_len"):
        vocab.encode(CAPTIONS[0], max_len=5)
    ids = vocab.encode(CAPTIONS[0], max_len=5, truncate=True)
    assert ids == [SOS_ID, vocab.id_of("the"), vocab.id_of("left"), vocab.id_of("robot"), EOS_ID]


def test_bad_words_raise():
    with pytest.raises(ValueError, match="unique"):
        Vocabulary(["a", "a"])
    with pytest.raises(ValueError, match="single lowercase"):
        Vocabulary(["Red"])
    with pytest.raises(ValueError, match="single lowercase"):
        Vocabulary(["<pad>"])


def test_save_load_round_trip(tmp_path):
    vocab = Vocabulary.build(CAPTIONS)
    vocab.save(tmp_path / "tokenizer.json")
    loaded = Vocabulary.load(tmp_path / "tokenizer.json")
    assert loaded == vocab and loaded.words == vocab.words
    assert loaded != Vocabulary.build(CAPTIONS[:1])


def test_load_foreign_file_raises(tmp_path):
    # e.g. a Hugging Face `tokenizers` file
    (tmp_path / "tokenizer.json").write_text(json.dumps({"version": "1.0", "model": {"type": "BPE"}}))
    with pytest.raises(ValueError, match="not a robodesc vocabulary"):
        Vocabulary.load(tmp_path / "tokenizer.json")
    (tmp_path / "garbage.json").write_text("not json")
    with pytest.raises(ValueError, match="not a robodesc vocabulary"):
        Vocabulary.load(tmp_path / "garbage.json")
    with pytest.raises(FileNotFoundError):
        Vocabulary.load(tmp_path / "missing.json")
