"""What a recording is asked for: `RecordConfig`, its command line, and the recorder's errors.

The error classes live here, below every recorder module, so `python -m dataset_builder.record` (whose
own module is then `__main__`) catches the very classes that the sharded recorder and the dataset I/O
raise.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, fields
from pathlib import Path

import draccus

from dataset_builder import seeding
from dataset_builder.conditions import CONDITIONS, check_condition, condition_choices, condition_tasks
from dataset_builder.language.schema import Color, GraspObject, Task
from dataset_builder.tasks import TASKS, Choices

CONTROL_HZ = 20


class RecordError(ValueError):
    """Bad recorder input; the message names the input and the valid choices."""


class RecordMismatchError(RecordError):
    """The root holds data recorded with other settings or physics: never to be added to or replaced."""


@dataclass
class RecordConfig:
    """Configuration of `python -m dataset_builder.record` (each field is documented by the comment above it).

    Slot k of a recording gets task `tasks[k % len(tasks)]` and seed `split offset + seed + k`, the split
    offset being that of the split under the condition (`dataset_builder.seeding`: disjoint blocks).
    """

    # Comma-separated tasks, e.g. "pick,exchange"; "all" = every implemented task
    tasks: str = "all"
    # Total number of episodes
    episodes: int = 10
    # Dataset folder (default: $HF_LEROBOT_HOME/<repo_id>)
    root: str | None = None
    # Dataset repository id
    repo_id: str = "local/robodesc"
    # Base seed: slot k records seed (split offset + seed + k)
    seed: int = 0
    # Seed range: train, val or test (disjoint blocks, and others per generalization condition)
    split: str = "train"
    # Front camera image side (pixels)
    camera_size: int = 128
    # Dataset fps, a divisor of the 20 Hz control rate. 5: every 4th control step is recorded (and
    # rendered); the captioner reads the first and last frame and a 64-step resampled trace, and half the
    # frames of 10 fps made an episode about a third cheaper.
    fps: int = 5
    # Pour: the particles ride with the container from the settle to the tilt (their contacts at rest
    # were most of a pour's physics); false simulates their contacts throughout (slower)
    carry_particles: bool = True
    # Generalization condition: standard (the cogent-action pairs held out), cogent_action, lighting,
    # object_variation or motion_variation (thesis Table 4.3)
    condition: str = "standard"
    # Comma-separated graspable objects allowed ("all")
    objects: str = "all"
    # Comma-separated colors allowed ("all")
    colors: str = "all"
    # Tries per episode slot before it is skipped
    max_attempts: int = 5
    # Share of episode slots that record a failure (0..1): an injected fault per try, the failure read
    # from the simulator, a try whose fault did not matter retried. 0 (default): every episode a success
    failure_rate: float = 0.0
    # Write the episodes' language (tags, captions, language rows). false: a policy rollout's dataset,
    # unlabeled: each task is the intended instruction, the simulator's success check only in meta/
    language: bool = True
    # First episode slot (shards of a larger recording start later)
    first_slot: int = 0
    # Parallel recording processes; > 1 records seed-range shards with datatrove, then merges them
    workers: int = 1
    # Episodes per shard when sharded
    shard_size: int = 25
    # SLURM partition to launch the shards on (default: run locally)
    slurm_partition: str | None = None
    # SLURM time limit per shard job
    slurm_time: str = "04:00:00"

    def __post_init__(self):
        if self.episodes <= 0:
            raise RecordError(f"--episodes must be a positive number of episodes; got {self.episodes}")
        if self.split not in seeding.SPLITS:
            raise RecordError(f"--split must be one of {list(seeding.SPLITS)}; got {self.split!r}")
        # (no percent signs in this class body: draccus puts trailing source into argparse help strings)
        if self.fps <= 0 or divmod(CONTROL_HZ, self.fps)[1]:
            valid = [f for f in range(1, CONTROL_HZ + 1) if not divmod(CONTROL_HZ, f)[1]]
            raise RecordError(
                f"--fps must divide the {CONTROL_HZ} Hz control rate, one of {valid}; got {self.fps}"
            )
        if not 32 <= self.camera_size <= 1024:
            raise RecordError(f"--camera_size must be between 32 and 1024 pixels; got {self.camera_size}")
        if not 0 < self.max_attempts <= seeding.MAX_ATTEMPTS:
            raise RecordError(
                f"--max_attempts must be in [1, {seeding.MAX_ATTEMPTS}]; got {self.max_attempts}"
            )
        if not isinstance(self.failure_rate, int | float) or not 0.0 <= self.failure_rate <= 1.0:
            raise RecordError(f"--failure_rate must be a share in [0, 1]; got {self.failure_rate}")
        if self.first_slot < 0:
            raise RecordError(f"--first_slot must be >= 0; got {self.first_slot}")
        if self.workers <= 0 or self.shard_size <= 0:
            raise RecordError(
                f"--workers and --shard_size must be positive; got {self.workers}, {self.shard_size}"
            )
        if self.seed < 0 or self.seed + self.first_slot + self.episodes > seeding.ATTEMPT_STRIDE:
            raise RecordError(
                f"--seed must be in [0, {seeding.ATTEMPT_STRIDE - self.episodes}]; got {self.seed}"
            )
        try:
            check_condition(self.condition)
        except ValueError:
            raise RecordError(
                f"--condition must be one of {list(CONDITIONS)}; got {self.condition!r}"
            ) from None
        self.task_list()
        self.choices()

    def task_list(self) -> list[Task]:
        """The tasks to record, validated against the implemented ones."""
        implemented = [t.value for t in TASKS]
        names = (
            implemented if self.tasks == "all" else [t.strip() for t in self.tasks.split(",") if t.strip()]
        )
        bad = [n for n in names if n not in implemented]
        if bad or not names:
            known = [t.value for t in Task]
            raise RecordError(
                f"unknown or unimplemented task(s) {bad or [self.tasks]} in --tasks; "
                f"implemented: {implemented}"
                f" (of the thesis' {known})"
            )
        try:
            return condition_tasks(self.condition, [Task(n) for n in dict.fromkeys(names)])
        except ValueError as e:
            raise RecordError(f"--condition/--tasks: {e}") from None

    def choices(self) -> Choices:
        """The allowed objects and colors, under the recording condition."""
        choices = Choices(
            objects=_parse_enum(self.objects, GraspObject, "--objects"),
            colors=_parse_enum(self.colors, Color, "--colors"),
        )
        try:
            choices = condition_choices(self.condition, choices)
            for task in self.task_list():
                choices.for_task(task)
        except ValueError as e:
            raise RecordError(f"--condition/--objects: {e}") from None
        return choices

    def dataset_root(self) -> Path:
        """The dataset folder."""
        if self.root is not None:
            return Path(self.root)
        from lerobot.utils.constants import HF_LEROBOT_HOME

        return HF_LEROBOT_HOME / self.repo_id

    def slots(self) -> range:
        """The episode slots of this recording."""
        return range(self.first_slot, self.first_slot + self.episodes)

    def slot_seed(self, slot: int, attempt: int = 0) -> int:
        """The seed of try `attempt` of episode slot `slot`."""
        return seeding.episode_seed(self.split, self.condition, self.seed, slot, attempt)

    def failure_slot(self, slot: int) -> bool:
        """Whether episode slot `slot` records a failure (drawn from its first seed: shards agree)."""
        from dataset_builder.faults import is_failure_slot

        return is_failure_slot(self.slot_seed(slot), self.failure_rate)


@dataclass
class RecordCLIConfig(RecordConfig):
    """`python -m dataset_builder.record` options: a RecordConfig plus what to do once it is recorded.

    Attributes:
        push_to_hub: Hub dataset repo (`namespace/name`) to upload the finished dataset to (None: never).
    """

    # Upload the finished dataset to this Hub dataset repo, e.g. "your-name/robodesc" (default: never)
    push_to_hub: str | None = None

    def recording(self) -> RecordConfig:
        """The RecordConfig part: what provenance records (uploading is not part of how the data was made)."""
        return RecordConfig(**{f.name: getattr(self, f.name) for f in fields(RecordConfig)})


def underscore_flags(argv: list[str]) -> list[str]:
    """`--camera-size=64` -> `--camera_size=64`: the dashed spelling of our flags, as well as draccus' own."""
    out = []
    for arg in argv:
        if arg.startswith("--"):
            name, sep, value = arg[2:].partition("=")
            arg = "--" + name.replace("-", "_") + sep + value
        out.append(arg)
    return out


def parse_config(cls, argv: list[str] | None):
    """Draccus parsing of our flags, in their underscore or dashed spelling.

    A bad value raises draccus' `ParsingError`, whose cause is the config's own `RecordError`
    (`dataset_builder.cli` prints that one).
    """
    return draccus.parse(cls, args=underscore_flags(sys.argv[1:] if argv is None else list(argv)))


def _parse_enum(text: str, enum, flag: str) -> tuple:
    if text == "all":
        return tuple(enum)
    names = [t.strip() for t in text.split(",") if t.strip()]
    valid = [e.value for e in enum]
    bad = [n for n in names if n not in valid]
    if bad or not names:
        raise RecordError(f"unknown value(s) {bad or [text]} in {flag}; valid: {valid}")
    return tuple(enum(n) for n in names)
