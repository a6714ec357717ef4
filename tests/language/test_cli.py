from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from tag_examples import EXCHANGE, TWIST

from dataset_builder.language import check_tags, generate, vocabulary

REPO = Path(__file__).resolve().parents[2]


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run(
        [sys.executable, "-m", "dataset_builder.language", *args],
        capture_output=True,
        text=True,
        cwd=REPO,
        env=env,
        timeout=60,
    )


def test_parse() -> None:
    proc = _run("parse", "The blue mug was handed to the right robot.")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout) == EXCHANGE


def test_parse_with_task() -> None:
    proc = _run("parse", "garbage", "--task", "twist")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout) == {
        "task": "twist",
        "action": "missing",
        "agent": "missing",
        "object": "missing",
    }


def test_generate_is_reproducible() -> None:
    first, second = (
        _run("generate", "--task", "pour", "--seed", "3"),
        _run("generate", "--task", "pour", "--seed", "3"),
    )
    assert first.returncode == 0, first.stderr
    assert first.stdout == second.stdout
    out = json.loads(first.stdout)
    assert set(out) == {"tags", "canonical", "paraphrases"}
    assert check_tags(out["tags"]) == out["tags"] and out["tags"]["task"] == "pour"
    caps = generate(out["tags"], 3)
    assert out["canonical"] == caps.canonical and out["paraphrases"] == caps.paraphrases


def test_generate_from_tags() -> None:
    proc = _run("generate", "--tags", json.dumps(TWIST), "--seed", "1")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["canonical"] == "The right robot twisted the jar lid."


def test_vocab() -> None:
    proc = _run("vocab")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["size"] == len(vocabulary()) and set(out["words"]) == vocabulary()


@pytest.mark.parametrize(
    "args",
    [("generate", "--task", "juggle"), ("parse", "hello", "--task", "juggle")],
)
def test_unknown_task_exits_2_listing_tasks(args: tuple[str, ...]) -> None:
    proc = _run(*args)
    assert proc.returncode == 2
    assert "juggle" in proc.stderr
    assert all(task in proc.stderr for task in ("pick", "exchange", "twist", "open", "pour"))


def test_bad_tags_exit_2() -> None:
    proc = _run(
        "generate",
        "--tags",
        '{"task": "twist", "action": "twist", "agent": "top robot", "object": "jar lid"}',
    )
    assert proc.returncode == 2 and "top robot" in proc.stderr
    proc = _run("generate", "--tags", "{not json")
    assert proc.returncode == 2 and "bad --tags" in proc.stderr
