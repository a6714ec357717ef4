"""Word vocabulary of the captioner, built from the training captions and saved as ``tokenizer.json``.

Tokenization is deliberately simple and fixed: lowercase, then the words matched by ``TOKEN_PATTERN``
(letters/digits, with inner apostrophes kept, e.g. ``robot's``, and open slots such as ``<object>``);
every other character, punctuation included, is dropped. The template captions use about 90 words, so no
sub-word scheme is needed.

Special tokens have fixed ids so that models can rely on them without a vocabulary at hand::

    <pad> = 0, <sos> = 1, <eos> = 2, <unk> = 3

Example:
    >>> vocab = Vocabulary.build(["The left robot took the red mug."])
    >>> ids = vocab.encode("the left robot took the red mug", max_len=10)
    >>> vocab.decode(ids)
    'the left robot took the red mug'
"""

from __future__ import annotations

import json
import logging
import re
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path

logger = logging.getLogger(__name__)

PAD_TOKEN, SOS_TOKEN, EOS_TOKEN, UNK_TOKEN = "<pad>", "<sos>", "<eos>", "<unk>"
SPECIAL_TOKENS = (PAD_TOKEN, SOS_TOKEN, EOS_TOKEN, UNK_TOKEN)
PAD_ID, SOS_ID, EOS_ID, UNK_ID = 0, 1, 2, 3

# Words, and the open slots of delexicalized sentences (`<object>`, `dataset_builder.language.roles`).
TOKEN_PATTERN = r"<[a-z0-9_]+>|[a-z0-9]+(?:'[a-z0-9]+)*"
_TOKEN_RE = re.compile(TOKEN_PATTERN)

# Written into tokenizer.json so that a foreign file (e.g. a Hugging Face tokenizers file) is refused.
FORMAT_NAME = "robodesc.vocabulary"
FORMAT_VERSION = 1


def tokenize(sentence: str) -> list[str]:
    """Split a sentence into lowercase words, dropping punctuation.

    Args:
        sentence: Any English sentence.

    Returns:
        The words, in order.
    """
    return _TOKEN_RE.findall(sentence.lower())


class Vocabulary:
    """Mapping between words and integer ids, with the four special tokens first.

    Args:
        words: The ordinary words, in id order (ids start at ``len(SPECIAL_TOKENS)``). Must not contain
            duplicates or special tokens.

    Raises:
        ValueError: If ``words`` contains a duplicate, a special token, or a string the tokenizer would
            not produce as a single word.
    """

    def __init__(self, words: Sequence[str]) -> None:
        words = list(words)
        if len(set(words)) != len(words):
            dupes = sorted(w for w, c in Counter(words).items() if c > 1)
            raise ValueError(f"`words` must be unique. Got duplicates {dupes}.")
        for w in words:
            if w in SPECIAL_TOKENS or tokenize(w) != [w]:
                raise ValueError(f"`words` must hold single lowercase tokens (see TOKEN_PATTERN). Got {w!r}.")
        self._itos: list[str] = [*SPECIAL_TOKENS, *words]
        self._stoi: dict[str, int] = {w: i for i, w in enumerate(self._itos)}

    @classmethod
    def build(cls, captions: Iterable[str], min_freq: int = 1) -> Vocabulary:
        """Build a vocabulary from training captions.

        Words are ordered by decreasing frequency, ties broken alphabetically, so the same captions
        always give the same ids.

        Args:
            captions: Training sentences.
            min_freq: Words seen fewer times than this map to ``<unk>``.

        Returns:
            The vocabulary.

        Raises:
            ValueError: If ``min_freq`` < 1.
        """
        if min_freq < 1:
            raise ValueError(f"`min_freq` must be >= 1. Got {min_freq}.")
        counts = Counter(w for c in captions for w in tokenize(c))
        kept = sorted((w for w, n in counts.items() if n >= min_freq), key=lambda w: (-counts[w], w))
        logger.info("Vocabulary: %d words kept of %d (min_freq=%d)", len(kept), len(counts), min_freq)
        return cls(kept)

    def __len__(self) -> int:
        return len(self._itos)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Vocabulary) and self._itos == other._itos

    def __hash__(self) -> int:
        return hash(tuple(self._itos))

    def __repr__(self) -> str:
        return f"Vocabulary({len(self)} tokens)"

    def __contains__(self, word: str) -> bool:
        return word in self._stoi

    @property
    def words(self) -> list[str]:
        """The ordinary words (without special tokens), in id order."""
        return self._itos[len(SPECIAL_TOKENS) :]

    def id_of(self, word: str) -> int:
        """Return the id of ``word`` (``UNK_ID`` if unknown)."""
        return self._stoi.get(word, UNK_ID)

    def word_of(self, idx: int) -> str:
        """Return the token string of id ``idx``.

        Raises:
            IndexError: If ``idx`` is not a valid id.
        """
        if not 0 <= idx < len(self._itos):
            raise IndexError(f"Token id must be in [0, {len(self._itos)}). Got {idx}.")
        return self._itos[idx]

    def encode(self, sentence: str, max_len: int, truncate: bool = False) -> list[int]:
        """Encode a sentence as ``<sos> w1 ... wn <eos> <pad> ...`` of exactly ``max_len`` ids.

        Args:
            sentence: The caption.
            max_len: Length of the returned list, ``<sos>`` and ``<eos>`` included (the thesis' 27), so
                at most ``max_len - 2`` words fit.
            truncate: If True, drop words beyond ``max_len - 2`` (``<eos>`` is kept); if False, raise.

        Returns:
            ``max_len`` token ids.

        Raises:
            ValueError: If ``max_len`` < 2, or the sentence is too long and ``truncate`` is False.
        """
        if max_len < 2:
            raise ValueError(f"`max_len` must be >= 2 (room for <sos> and <eos>). Got {max_len}.")
        words = tokenize(sentence)
        if len(words) > max_len - 2:
            if not truncate:
                raise ValueError(
                    f"Sentence has {len(words)} words, more than max_len - 2 = {max_len - 2}: {sentence!r}. "
                    "Raise `max_len` or pass truncate=True."
                )
            words = words[: max_len - 2]
        ids = [SOS_ID, *(self.id_of(w) for w in words), EOS_ID]
        return ids + [PAD_ID] * (max_len - len(ids))

    def decode(self, ids: Iterable[int]) -> str:
        """Turn token ids back into a sentence.

        ``<sos>`` and ``<pad>`` are skipped, decoding stops at the first ``<eos>``, and unknown words
        come out as ``<unk>``.

        Args:
            ids: Token ids, e.g. a row of a batch or a generated sequence.

        Returns:
            The words joined by single spaces.
        """
        words = []
        for i in ids:
            i = int(i)
            if i == EOS_ID:
                break
            if i in (PAD_ID, SOS_ID):
                continue
            words.append(self.word_of(i))
        return " ".join(words)

    def decode_batch(self, ids: Iterable[Iterable[int]]) -> list[str]:
        """Decode each row of ``ids`` (see ``decode``)."""
        return [self.decode(row) for row in ids]

    def to_dict(self) -> dict:
        """Return the JSON-able description of this vocabulary (the content of tokenizer.json)."""
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "lowercase": True,
            "token_pattern": TOKEN_PATTERN,
            "special_tokens": list(SPECIAL_TOKENS),
            "itos": self._itos,
        }

    @classmethod
    def from_dict(cls, data: dict, source: str = "<dict>") -> Vocabulary:
        """Rebuild a vocabulary from ``to_dict`` output.

        Args:
            data: The parsed JSON.
            source: Where ``data`` came from, for error messages.

        Returns:
            The vocabulary.

        Raises:
            ValueError: If ``data`` was not written by this class, or by an incompatible version.
        """
        if not isinstance(data, dict) or data.get("format") != FORMAT_NAME:
            found = data.get("format") if isinstance(data, dict) else type(data).__name__
            raise ValueError(
                f"{source} is not a robodesc vocabulary file: "
                f"expected format {FORMAT_NAME!r}, found {found!r}."
            )
        if data.get("version") != FORMAT_VERSION:
            raise ValueError(f"{source}: vocabulary version {data.get('version')!r} is not {FORMAT_VERSION}.")
        if data.get("token_pattern") != TOKEN_PATTERN:
            raise ValueError(
                f"{source}: token_pattern {data.get('token_pattern')!r} differs from {TOKEN_PATTERN!r}."
            )
        itos = data.get("itos")
        if not isinstance(itos, list) or tuple(itos[: len(SPECIAL_TOKENS)]) != SPECIAL_TOKENS:
            raise ValueError(f"{source}: `itos` must start with the special tokens {list(SPECIAL_TOKENS)}.")
        return cls(itos[len(SPECIAL_TOKENS) :])

    def save(self, path: str | Path) -> None:
        """Write the vocabulary as JSON (conventionally ``tokenizer.json`` beside the weights)."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=1) + "\n", encoding="utf-8")

    @classmethod
    def load(cls, path: str | Path) -> Vocabulary:
        """Read a vocabulary written by ``save``.

        Raises:
            FileNotFoundError: If ``path`` does not exist.
            ValueError: If the file is not JSON or not a robodesc vocabulary.
        """
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as e:
            raise ValueError(f"{path} is not a robodesc vocabulary file: invalid JSON ({e}).") from e
        return cls.from_dict(data, source=str(path))
