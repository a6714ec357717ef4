"""Tries bad inputs on every robodesc command line and writes what each one answers to docs/reliability.md.

    python scripts/bad_inputs.py                 # every probe (records a 2-episode dataset), writes the doc
    python scripts/bad_inputs.py --quick --check # one probe per command, no recording; exit 1 on a bad answer

Each probe runs the real command (`python -m ...`) in a subprocess on inputs made in a scratch folder:
regular files and foreign folders as roots, datasets of other settings, a locked root, checkpoints with
a tampered vocabulary or truncated weights, a dataset with a deleted parquet or a truncated video. The
answer expected of each: exit 2 and one line on stderr naming the input, never a traceback. The table
shows the scratch folder as `<tmp>` and drops log timestamps, so it changes only when an answer does
(tests/setup/test_bad_inputs.py checks the quick probes against it).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "reliability.md"
RECORD = ("--tasks", "pick", "--episodes", "2", "--fps", "10", "--camera_size", "32")
LOCK_HOLDER = """
import sys, time
from pathlib import Path
from dataset_builder.root_guard import root_lock
with root_lock(Path(sys.argv[1])):
    print("held", flush=True)
    time.sleep(600)
"""


@dataclass
class Probe:
    """One bad input: the command, its arguments (`{t}` is the scratch folder) and what is wrong."""

    module: str
    what: str
    args: tuple[str, ...]
    quick: bool = False  # in the quick subset (one per command, nothing recorded)
    needs_recording: bool = False
    lock: str | None = None  # a root (in the scratch folder) that another recorder holds meanwhile

    def command(self, tmp: Path) -> list[str]:
        """The argument vector of the probe."""
        return [sys.executable, "-m", self.module, *(a.format(t=tmp) for a in self.args)]


@dataclass
class Answer:
    """What a probe's command answered."""

    code: int
    lines: list[str] = field(default_factory=list)  # non-empty stderr lines, normalized

    @property
    def ok(self) -> bool:
        """Exit 2 with one line and no traceback."""
        return self.code == 2 and len(self.lines) == 1 and "Traceback" not in self.lines[0]


def _record(what: str, *args: str, **kw) -> Probe:
    return Probe("dataset_builder.record", what, (*RECORD, *args), **kw)


def _dataset_probes() -> list[Probe]:
    """Probes of the recorder, the validator and the dataset push."""
    validate, push, sharded = "dataset_builder.validate", "dataset_builder.push", ("--workers", "2")
    return [
        _record("--episodes 0", "--episodes", "0", "--root", "{t}/new", quick=True),
        _record("an unknown task", "--tasks", "pick,fly", "--root", "{t}/new"),
        _record("an fps that does not divide 20 Hz", "--fps", "7", "--root", "{t}/new"),
        _record("an unknown flag", "--bogus", "1"),
        _record("--root a regular file", "--root", "{t}/file", quick=True),
        _record("--root a regular file, sharded", *sharded, "--root", "{t}/file"),
        _record("--root inside a regular file", "--root", "{t}/file/ds"),
        _record("--root a folder that is not a dataset, sharded", *sharded, "--root", "{t}/junk"),
        _record("--root a dataset of another fps, sharded", *sharded, "--fps", "5", "--root", "{t}/fake_ds"),
        _record("--root a dataset of another camera size", "--camera_size", "64", "--root", "{t}/fake_ds"),
        _record(
            "--root a complete dataset of another condition, sharded",
            *(*sharded, "--condition", "lighting", "--root", "{t}/fake_done"),
        ),
        _record("--root another recorder is writing, sharded", *sharded, "--root", "{t}/held", lock="held"),
        _record("--push_to_hub a local repo id", "--root", "{t}/new", "--push_to_hub", "local/x"),
        _record("--failure_rate above 1", "--failure_rate", "1.5", "--root", "{t}/new"),
        _record("--failure_rate not a number", "--failure_rate", "half", "--root", "{t}/new"),
        _record(
            "--root a dataset recorded without failures, --failure_rate 0.5",
            *("--failure_rate", "0.5", "--root", "{t}/ds"),
            needs_recording=True,
        ),
        _record("--language false onto a recording with it", "--language", "false", "--root", "{t}/fake_ds"),
        Probe(validate, "a folder that does not exist", ("{t}/nowhere",), quick=True),
        Probe(validate, "a folder that is not a dataset", ("{t}/junk",)),
        Probe(
            validate, "a dataset with a deleted data parquet", ("{t}/ds_no_parquet",), needs_recording=True
        ),
        Probe(push, "a malformed repo id", ("{t}/junk", "--repo-id", "bad//id"), quick=True),
        Probe(push, "offline (HF_HUB_OFFLINE=1)", ("{t}/junk", "--repo-id", "me/x")),
    ]


def _model_probes() -> list[Probe]:
    """Probes of the commands that train, score, describe, annotate and publish a model."""
    train, ev, desc, hub = "robodesc.train", "robodesc.evaluate", "robodesc.describe", "robodesc.hub"
    study, success = "robodesc.study", "robodesc.success"
    return [
        Probe(train, "a step count that is not a number", ("--steps=abc",), quick=True),
        Probe(
            train,
            "--dataset.root that does not exist",
            ("--dataset.root={t}/nowhere", "--output_dir={t}/out"),
        ),
        Probe(
            ev,
            "--checkpoint that does not exist",
            ("--checkpoint={t}/nowhere", "--dataset.root={t}/junk"),
            quick=True,
        ),
        Probe(
            ev,
            "a vocabulary with left and right swapped",
            ("--checkpoint={t}/ckpt_swapped", "--dataset.root={t}/junk"),
        ),
        Probe(
            ev, "a truncated model.safetensors", ("--checkpoint={t}/ckpt_trunc", "--dataset.root={t}/junk")
        ),
        Probe(
            ev,
            "a dataset with a deleted data parquet",
            ("--checkpoint={t}/ckpt", "--dataset.root={t}/ds_no_parquet"),
            needs_recording=True,
        ),
        Probe(
            desc,
            "--episode=-1",
            ("--checkpoint={t}/ckpt", "--dataset.root={t}/ds", "--episode=-1"),
            quick=True,
        ),
        Probe(desc, "no --dataset.root (nor files)", ("--checkpoint={t}/ckpt", "--episode=3")),
        Probe(
            desc, "a truncated model.safetensors", ("--checkpoint={t}/ckpt_trunc", "--joints={t}/trace.npy")
        ),
        Probe(desc, "a joint trace of an unknown format", ("--checkpoint={t}/ckpt", "--joints={t}/file")),
        Probe(
            desc,
            "a truncated video",
            ("--checkpoint={t}/ckpt", "--dataset.root={t}/ds_short_mp4"),
            needs_recording=True,
        ),
        Probe(
            "robodesc.annotate",
            "--dataset.root that does not exist",
            ("--checkpoint={t}/ckpt", "--dataset.root={t}/nowhere"),
        ),
        Probe(
            "robodesc.annotate",
            "--output_root a folder that is not an annotation",
            ("--checkpoint={t}/ckpt", "--dataset.root={t}/ds", "--output_root={t}/junk"),
            needs_recording=True,
        ),
        Probe(success, "--annotated that does not exist", ("--annotated={t}/nowhere",)),
        Probe(success, "--annotated a dataset that is not annotated", ("--annotated={t}/fake_ds",)),
        Probe(
            hub, "a malformed repo id", ("push", "--checkpoint={t}/ckpt", "--repo-id", "bad//id"), quick=True
        ),
        Probe(hub, "no --repo-id", ("push", "--checkpoint={t}/ckpt")),
        Probe(study, "an unknown flag", ("comparison", "--bogus=1"), quick=True),
        Probe(study, "an unknown subcommand", ("tables",)),
        Probe(
            study,
            "failures on a set that does not exist",
            ("failures", "--checkpoint={t}/ckpt", "--set.root={t}/nowhere", "--output_dir={t}/out"),
        ),
    ]


def _probes() -> list[Probe]:
    return _dataset_probes() + _model_probes()


def make_inputs(tmp: Path, recording: bool) -> None:
    """The bad (and good) inputs the probes name, in `tmp`."""
    sys.path.insert(0, str(REPO))
    import numpy as np
    import torch

    from dataset_builder import features as F
    from dataset_builder.provenance import write_provenance
    from dataset_builder.record import RecordConfig
    from robodesc.data.vocab import Vocabulary
    from robodesc.models.m2t import M2TConfig, M2TModel

    (tmp / "file").write_text("not a dataset\n")
    (tmp / "junk").mkdir()
    (tmp / "junk" / "notes.txt").write_text("mine\n")
    for name, done in (("fake_ds", 0), ("fake_done", 2)):  # what the recorder's guard reads of a dataset
        cfg = RecordConfig(tasks="pick", episodes=2, fps=10, camera_size=32)
        write_provenance(tmp / name, cfg, episodes_done=done, next_slot=done)
        info = {"features": {F.OBS_IMAGE: {"dtype": "video", "info": {"video.codec": "h264"}}}}
        (tmp / name / "meta" / "info.json").write_text(json.dumps(info))
    vocab = Vocabulary.build(["the left robot took the red mug", "the right robot twisted the jar lid"])
    torch.manual_seed(0)
    config = M2TConfig(
        modality="both", d_model=32, n_heads=4, d_ff=64, n_joint_steps=8, vocab_size=len(vocab)
    )
    M2TModel(config, vocab).save_pretrained(tmp / "ckpt")
    shutil.copytree(tmp / "ckpt", tmp / "ckpt_swapped")
    words = tmp / "ckpt_swapped" / "tokenizer.json"
    words.write_text(
        words.read_text().replace('"left"', '"@"').replace('"right"', '"left"').replace('"@"', '"right"')
    )
    shutil.copytree(tmp / "ckpt", tmp / "ckpt_trunc")
    weights = tmp / "ckpt_trunc" / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
    np.save(tmp / "trace.npy", np.zeros((10, 14), np.float32))
    if recording:
        _record_dataset(tmp)


def _record_dataset(tmp: Path) -> None:
    from dataset_builder.record import RecordConfig, record

    record(
        RecordConfig(tasks="pick", episodes=2, fps=10, camera_size=32, root=str(tmp / "ds")), progress=False
    )
    shutil.copytree(tmp / "ds", tmp / "ds_no_parquet")
    next((tmp / "ds_no_parquet" / "data").rglob("*.parquet")).unlink()
    shutil.copytree(tmp / "ds", tmp / "ds_short_mp4")
    video = next((tmp / "ds_short_mp4" / "videos").rglob("*.mp4"))
    video.write_bytes(video.read_bytes()[: video.stat().st_size // 3])


_TIMESTAMP = re.compile(r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d+ ")


def run(probe: Probe, tmp: Path) -> Answer:
    """Runs one probe; its exit code and normalized stderr lines."""
    env = dict(
        os.environ, HF_HUB_OFFLINE="1", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), PYTHONPATH=str(REPO)
    )
    holder = None
    if probe.lock is not None:
        holder = subprocess.Popen(
            [sys.executable, "-c", LOCK_HOLDER, str(tmp / probe.lock)],
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
        holder.stdout.readline()  # "held"
    try:
        proc = subprocess.run(
            probe.command(tmp), capture_output=True, text=True, env=env, cwd=tmp, timeout=600
        )
    finally:
        if holder is not None:
            holder.kill()
            holder.wait()
    lines = [
        _TIMESTAMP.sub("", ln).replace(str(tmp), "<tmp>") for ln in proc.stderr.splitlines() if ln.strip()
    ]
    return Answer(proc.returncode, lines)


def row(probe: Probe, answer: Answer) -> str:
    """The table row of a probe."""
    message = " / ".join(answer.lines[-3:]).replace("|", "\\|")
    return f"| `{probe.module}` | {probe.what} | {answer.code} | {message} |"


def render(rows: list[str]) -> str:
    """docs/reliability.md."""
    head = [
        "# Bad inputs and what each command answers",
        "",
        "Generated by `python scripts/bad_inputs.py` (do not edit by hand): every row ran the command on",
        "the input it names, in a scratch folder shown as `<tmp>`. Each answer is exit 2 and one line on",
        "stderr naming the input; `--debug` shows the traceback instead.",
        "",
        "| Command | Bad input | Exit | Message |",
        "|---|---|---|---|",
    ]
    return "\n".join([*head, *rows]) + "\n"


def main(argv: list[str] | None = None) -> int:
    """CLI: run the probes, write (or with --check, only check) the table."""
    p = argparse.ArgumentParser(prog="python scripts/bad_inputs.py", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="one probe per command, nothing recorded")
    p.add_argument("--check", action="store_true", help="do not write the doc; exit 1 on a bad answer")
    args = p.parse_args(argv)
    probes = [pr for pr in _probes() if pr.quick or not args.quick]
    with tempfile.TemporaryDirectory(prefix="robodesc-bad-inputs-") as scratch:
        tmp = Path(scratch)
        make_inputs(tmp, recording=any(pr.needs_recording for pr in probes))
        results = [(pr, run(pr, tmp)) for pr in probes]
    bad = [(pr, a) for pr, a in results if not a.ok]
    for pr, a in bad:
        print(
            f"not one line and exit 2: {pr.module} {pr.what}: exit {a.code}: {a.lines[-5:]}", file=sys.stderr
        )
    rows = [row(pr, a) for pr, a in results]
    if args.check:
        print("\n".join(rows))
        return 1 if bad else 0
    DOC.write_text(render(rows))
    print(f"wrote {DOC} ({len(rows)} probes, {len(bad)} not answered with one line and exit 2)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
