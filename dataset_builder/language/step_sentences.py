"""Step sentences: each step of an episode in words, and words read back into steps and tags.

Sentences are present tense ("The left robot grasps the red mug."), built from the same word tables and
slot options as the episode sentence (`templates.slot_options`): within one episode every robot, object,
bowl and location is named the same way, drawn once from a generator seeded with the episode seed; each
step draws one of its structures. The first structure of every step is its canonical one. Memory
sentences are the canonical structure in the past tense ("The left robot grasped the red mug.").
`read_steps` reads a sentence sequence back into the episode's tags through the inverse engine.
"""

from __future__ import annotations

import dataclasses
import functools
import random
import re
import string
from collections.abc import Mapping, Sequence

from .inverse import parse, spot, tokenize
from .schema import MISSING, TASK_TAGS, Agent, Tag, Task
from .steps import TASK_STEPS, Role, Step, StepKind
from .tagsets import other_agent
from .templates import slot_options

K = StepKind
_THING = "the {color} {object}"  # Pick and Exchange name the object with its colour
_POURED = "the {color1} {object1}"
_UP = ("the {subject} moves its gripper up and away.", "the {subject} raises its empty gripper.")
_GRASP = ("the {subject} grasps " + _THING + ".", "the {subject} closes its gripper on " + _THING + ".")
_LIFT = ("the {subject} lifts " + _THING + ".", "the {subject} raises " + _THING + ".")
_LID = "the {object}"
STEP_STRUCTURES: dict[Task, dict[StepKind, tuple[str, ...]]] = {
    Task.PICK: {
        K.REACH: (
            "the {subject} moves above " + _THING + " at {loc}.",
            "the {subject} reaches over " + _THING + " at {loc}.",
        ),
        K.LOWER: ("the {subject} lowers its gripper around " + _THING + ".",),
        K.GRASP: _GRASP,
        K.LIFT: _LIFT,
        K.HOLD: ("the {subject} holds " + _THING + " up.", "the {subject} keeps " + _THING + " in the air."),
    },
    Task.EXCHANGE: {
        K.WAIT_BELOW: (
            "the {subject} moves under the handover point.",
            "the {subject} waits below the handover point.",
        ),
        K.REACH: ("the {subject} moves above " + _THING + ".", "the {subject} reaches over " + _THING + "."),
        K.LOWER: ("the {subject} lowers its gripper around " + _THING + ".",),
        K.GRASP: _GRASP,
        K.LIFT: _LIFT,
        K.CARRY: (
            "the {subject} carries " + _THING + " to the handover point.",
            "the {subject} brings " + _THING + " to the handover point.",
        ),
        K.TAKE: (
            "the {subject} grasps " + _THING + " from below.",
            "the {subject} takes hold of " + _THING + " from below.",
        ),
        K.HAND_OVER: (
            "the {subject} hands " + _THING + " over to the {other}.",
            "the {subject} lets go of " + _THING + " for the {other}.",
        ),
        K.BRING: ("the {subject} pulls " + _THING + " towards itself.",),
        K.RETURN: ("the {subject} returns to its start pose.", "the {subject} moves its arm home."),
    },
    Task.TWIST: {
        K.APPROACH_SIDE: (
            "the {subject} moves its gripper beside the jar.",
            "the {subject} reaches for the jar from the side.",
        ),
        K.GRASP_SIDE: (
            "the {subject} grasps the jar from the side.",
            "the {subject} holds the jar steady from the side.",
        ),
        K.REACH: ("the {subject} moves above " + _LID + ".",),
        K.LOWER: ("the {subject} lowers its gripper onto " + _LID + ".",),
        K.GRASP: ("the {subject} grasps " + _LID + ".", "the {subject} closes its gripper on " + _LID + "."),
        K.TWIST: ("the {subject} twists " + _LID + ".", "the {subject} turns " + _LID + " a quarter turn."),
        K.RELEASE: ("the {subject} releases " + _LID + ".", "the {subject} lets go of " + _LID + "."),
        K.RISE: _UP,
    },
    Task.OPEN: {
        K.REACH: ("the {subject} moves above " + _LID + ".",),
        K.LOWER: ("the {subject} lowers its gripper to the knob on " + _LID + ".",),
        K.GRASP: ("the {subject} grasps " + _LID + " by its knob.",),
        K.LIFT: ("the {subject} lifts " + _LID + " off the saucepan.",),
        K.CARRY: ("the {subject} carries " + _LID + " {dir}.", "the {subject} moves " + _LID + " {dir}."),
        K.PUT_DOWN: (
            "the {subject} puts " + _LID + " down on the table.",
            "the {subject} sets " + _LID + " down on the table.",
        ),
        K.RELEASE: ("the {subject} releases " + _LID + ".", "the {subject} lets go of " + _LID + "."),
        K.RISE: _UP,
    },
    Task.POUR: {
        K.APPROACH_SIDE: (
            "the {subject} moves its gripper beside " + _POURED + ".",
            "the {subject} reaches for " + _POURED + " from the side.",
        ),
        K.GRASP_SIDE: ("the {subject} grasps " + _POURED + " from the side.",),
        K.LIFT: ("the {subject} lifts " + _POURED + ".", "the {subject} raises " + _POURED + "."),
        K.CARRY: (
            "the {subject} carries " + _POURED + " over the {bowl} at {loc}.",
            "the {subject} brings " + _POURED + " over the {bowl} at {loc}.",
        ),
        K.POUR: (
            "the {subject} tilts " + _POURED + " and pours it {quantity} into the bowl.",
            "the {subject} {quantity} empties " + _POURED + " into the bowl.",
        ),
        K.UPRIGHT: ("the {subject} turns " + _POURED + " upright again.",),
        K.WITHDRAW: ("the {subject} moves " + _POURED + " away from the bowl.",),
    },
}
"""Present-tense structures per task and step; slots as in `templates.py` plus {subject} (the robot
taking the step) and {other} (the other robot)."""

# The verbs of the canonical structures in the past tense, for memory sentences.
PAST = {
    "moves": "moved",
    "lowers": "lowered",
    "grasps": "grasped",
    "lifts": "lifted",
    "holds": "held",
    "carries": "carried",
    "hands": "handed",
    "pulls": "pulled",
    "returns": "returned",
    "twists": "twisted",
    "releases": "released",
    "puts": "put",
    "tilts": "tilted",
    "pours": "poured",
    "turns": "turned",
}
OUTCOMES = frozenset(
    (K.GRASP, K.GRASP_SIDE, K.LIFT, K.TAKE, K.HAND_OVER, K.TWIST, K.PUT_DOWN, K.RELEASE, K.POUR)
)
"""Steps that change the world; memory keeps these and drops how they were reached (MEM's rule)."""

_DIR_FRAMES = ("to the", "on the")  # the Open direction phrases that read well after a motion verb


def _finish(text: str) -> str:
    return text[0].upper() + text[1:]


@functools.cache
def _slots(structure: str) -> tuple[str, ...]:
    return tuple(name for _, name, _, _ in string.Formatter().parse(structure) if name)


def _fills(tags: Mapping[str, str], rng: random.Random) -> dict[str, object]:
    """One phrase per slot for the whole episode (robots as a noun index over both sides)."""
    task = tags["task"]
    agent_nouns = slot_options({"task": task, "agent": Agent.LEFT.value}, "agent")
    fills: dict[str, object] = {"noun": rng.randrange(len(agent_nouns))}
    names = {n for structs in STEP_STRUCTURES[Task(task)].values() for s in structs for n in _slots(s)}
    for name in sorted(names - {"subject", "other"}):
        options = slot_options(tags, name)
        if name == "dir":
            options = tuple(o for o in options if o.startswith(_DIR_FRAMES))
        fills[name] = options[rng.randrange(len(options))]
    return fills


def _robot(task: str, agent: str, noun: object) -> str:
    return slot_options({"task": task, "agent": agent}, "agent")[int(noun)]


def _fill(structure: str, task: str, step: Step, fills: Mapping[str, object]) -> str:
    values = {k: v for k, v in fills.items() if k != "noun"}
    values["subject"] = _robot(task, step.agent, fills["noun"])
    values["other"] = _robot(task, other_agent(step.agent), fills["noun"])
    return _finish(structure.format(**{n: values[n] for n in _slots(structure)}))


@dataclasses.dataclass(frozen=True)
class StepSentences:
    """The sentences of an episode's steps.

    Attributes:
        subtasks: One present-tense sentence per step.
        done: The past-tense (memory) sentence of each step.
        outcome: Whether each step is one of `OUTCOMES`.
    """

    subtasks: list[str]
    done: list[str]
    outcome: tuple[bool, ...]

    def memory(self, k: int) -> str:
        """What has been done when step `k` (>= 1) starts: the outcomes so far, else the last step."""
        kept = [self.done[i] for i in range(k) if self.outcome[i]] or [self.done[k - 1]]
        return " ".join(kept)


def render_steps(tags: Mapping[str, str], steps: Sequence[Step], seed: int) -> StepSentences:
    """The sentences of an episode's steps, seeded like its paraphrases.

    Args:
        tags: The episode's (valid) tags; they name the object, bowl, location and quantity.
        steps: The steps taken, in order.
        seed: The episode seed.

    Raises:
        KeyError: A step kind that the task's expert never takes.
    """
    task = tags["task"]
    rng = random.Random(f"robodesc-steps:{seed}")
    fills = _fills(tags, rng)
    subtasks, done = [], []
    for step in steps:
        structures = STEP_STRUCTURES[Task(task)][step.kind]
        subtasks.append(_fill(structures[rng.randrange(len(structures))], task, step, fills))
        past = " ".join(PAST.get(w, w) for w in structures[0].split(" "))
        done.append(_fill(past, task, step, fills))
    return StepSentences(subtasks, done, tuple(s.kind in OUTCOMES for s in steps))


@functools.cache
def _patterns(task: Task) -> tuple[tuple[re.Pattern, StepKind], ...]:
    """Each structure of the task as a regular expression over lower-case text, most literal text first."""
    out = []
    for kind, structures in STEP_STRUCTURES[task].items():
        for s in structures:
            pieces = re.split(r"\{\w+\}", s)
            pattern = re.compile("^" + "(.+)".join(re.escape(p) for p in pieces) + "$")
            out.append((len("".join(pieces)), pattern, kind))
    return tuple((p, k) for _, p, k in sorted(out, key=lambda x: -x[0]))


def step_kind(sentence: str, task: Task | str) -> StepKind | None:
    """The step a sentence of `task` describes (None: no structure of the task fits)."""
    text = " ".join(sentence.lower().split())
    for pattern, kind in _patterns(Task(task)):
        if pattern.match(text):
            return kind
    return None


def subject(sentence: str) -> str | None:
    """The robot a step sentence starts with (its first robot phrase), None if it names none."""
    return next((m.value for m in spot(tokenize(sentence)) if m.kind == "agent"), None)


def _is_subsequence(kinds: list[StepKind], task: Task) -> bool:
    it = iter(k for k, _ in TASK_STEPS[task])
    return all(any(k == t for t in it) for k in kinds)


def read_steps(sentences: Sequence[str]) -> tuple[dict[str, str], list[Step | None]]:
    """The tags a step sentence sequence states, through the inverse engine, and the steps read.

    The task is the one whose structures fit every sentence and whose step order the sentences follow; a
    robot is assigned the role of the steps it takes (`TASK_STEPS`), every other tag is read by
    `inverse.parse` from the sentences that name it. A tag named two ways is not recovered (MISSING).

    Returns:
        (`{"task": ..., "action": ..., <tag>: <value or MISSING>}`, one `Step` per sentence or None where
        it was not read). Without a fitting task: `({"task": MISSING, "action": MISSING}, [None, ...])`.
    """
    fitting = []
    for task in Task:
        kinds = [step_kind(s, task) for s in sentences]
        if sentences and None not in kinds and _is_subsequence(kinds, task):
            fitting.append((task, kinds))
    if len(fitting) != 1:
        return {"task": MISSING, Tag.ACTION.value: MISSING}, [None] * len(sentences)
    task, kinds = fitting[0]
    roles = dict(TASK_STEPS[task])
    seen: dict[str, set[str]] = {t.value: set() for t in TASK_TAGS[task] if t is not Tag.ACTION}
    seen[Role.HOLDER.value] = set()
    steps: list[Step | None] = []
    for sentence, kind in zip(sentences, kinds, strict=True):
        who = subject(sentence)
        steps.append(None if who is None else Step(kind, who))
        if who is not None:
            seen[roles[kind].value].add(who)
        for tag, value in parse(sentence, task=task.value).items():
            if tag in seen and tag not in {r.value for r in Role} and value != MISSING:
                seen[tag].add(value)
    holders = seen.pop(Role.HOLDER.value)
    out = {"task": task.value, Tag.ACTION.value: task.value}
    for tag, values in seen.items():
        out[tag] = values.pop() if len(values) == 1 else MISSING
    if holders and holders != {other_agent(out.get(Tag.AGENT.value, Agent.LEFT.value))}:
        out[Tag.AGENT.value] = MISSING  # the holder must be the robot that does not twist
    return out, steps


def plan_text(subtasks: Sequence[str]) -> str:
    """The plan row: the steps as a numbered list (lerobot's plan format)."""
    return "\n".join(f"{i}. {s}" for i, s in enumerate(subtasks, start=1))
