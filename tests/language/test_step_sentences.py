"""Steps and their sentences: every structure of every step reads back to its step and to the tags."""

from __future__ import annotations

import itertools
import random
import re

import pytest
from tag_examples import PICK

from dataset_builder.language import MISSING, Task, all_tag_sets, sample_tags
from dataset_builder.language.step_sentences import (
    STEP_STRUCTURES,
    plan_text,
    read_steps,
    render_steps,
    step_kind,
)
from dataset_builder.language.steps import TASK_STEPS, Role, Step, StepKind, StepLog, task_steps
from dataset_builder.language.tagsets import other_agent

TASKS = list(Task)


def _steps(tags: dict) -> list[Step]:
    """The task's steps with the robots of `tags` in their roles."""
    main = tags.get("agent") or tags["agent1"]
    who = {
        Role.AGENT: main,
        Role.GIVER: main,
        Role.RECEIVER: other_agent(main),
        Role.HOLDER: other_agent(main),
    }
    return [Step(kind, who[role]) for kind, role in TASK_STEPS[Task(tags["task"])]]


def _tag_sets(task: Task, n: int = 60) -> list[dict]:
    sets = list(itertools.islice(all_tag_sets(task.value), 2000))
    return random.Random(0).sample(sets, min(n, len(sets)))


def test_task_steps_are_the_experts_order_and_roles():
    K, R = StepKind, Role
    assert TASK_STEPS[Task.PICK] == ((K.REACH, R.AGENT), (K.LOWER, R.AGENT), (K.GRASP, R.AGENT),
                                     (K.LIFT, R.AGENT), (K.HOLD, R.AGENT))  # fmt: skip
    exchange = TASK_STEPS[Task.EXCHANGE]
    assert len(exchange) == 10 and exchange[0] == (K.WAIT_BELOW, R.RECEIVER)
    assert exchange[1:6] == tuple((k, R.GIVER) for k in (K.REACH, K.LOWER, K.GRASP, K.LIFT, K.CARRY))
    assert exchange[6:] == ((K.TAKE, R.RECEIVER), (K.HAND_OVER, R.GIVER), (K.BRING, R.RECEIVER),
                            (K.RETURN, R.GIVER))  # fmt: skip
    twist = TASK_STEPS[Task.TWIST]
    assert twist[:3] == ((K.APPROACH_SIDE, R.HOLDER), (K.GRASP_SIDE, R.HOLDER), (K.REACH, R.AGENT))
    assert len(twist) == 8 and twist[-1] == (K.RISE, R.AGENT)
    assert [k for k, _ in TASK_STEPS[Task.OPEN]][4:] == [K.CARRY, K.PUT_DOWN, K.RELEASE, K.RISE]
    assert TASK_STEPS[Task.POUR][-3:] == ((K.POUR, R.AGENT), (K.UPRIGHT, R.AGENT), (K.WITHDRAW, R.AGENT))
    assert list(TASK_STEPS) == TASKS and all(type(s) is tuple for s in TASK_STEPS.values())
    assert {r for steps in TASK_STEPS.values() for _, r in steps} == set(Role)


@pytest.mark.parametrize("task", TASKS, ids=lambda t: t.value)
def test_rendered_steps_read_back_to_the_tags_and_the_steps(task):
    used: set[str] = set()
    sets = _tag_sets(task)
    for k in range(60):
        tags = sets[k % len(sets)]
        steps = _steps(tags)
        sentences = render_steps(tags, steps, seed=k)
        read, got = read_steps(sentences.subtasks)
        assert read == tags, sentences.subtasks
        assert got == steps
        used |= {s.lower() for s in sentences.subtasks}
    # the seeds reach every structure of every step
    for structures in STEP_STRUCTURES[task].values():
        for s in structures:
            pattern = re.compile("(.+)".join(re.escape(p) for p in re.split(r"\{\w+\}", s)))
            assert any(pattern.fullmatch(u) for u in used), s


@pytest.mark.parametrize("task", TASKS, ids=lambda t: t.value)
def test_every_structure_names_one_step(task):
    tags = sample_tags(task.value, random.Random(1))
    for (kind, _), step in zip(TASK_STEPS[task], _steps(tags), strict=True):
        for seed in range(20):  # a structure drawn at random each time
            text = render_steps(tags, [step], seed).subtasks[0]
            assert step_kind(text, task) is kind, text


def test_no_task_reads_as_another():
    """No task's full step sequence fits another task's structures in order."""
    for task in TASKS:
        tags = sample_tags(task.value, random.Random(2))
        read, _ = read_steps(render_steps(tags, _steps(tags), seed=3).subtasks)
        assert read["action"] == task.value


def test_a_wrong_order_or_a_conflict_is_not_read_as_the_tags():
    tags = PICK
    sentences = render_steps(tags, _steps(tags), seed=0).subtasks
    assert read_steps(sentences[::-1])[0] == {"task": MISSING, "action": MISSING}
    other = {**tags, "agent": "right robot"}
    mixed = sentences[:2] + render_steps(other, _steps(other), seed=0).subtasks[2:]
    assert read_steps(mixed)[0]["agent"] == MISSING  # two robots in the role of one
    assert read_steps([])[0]["task"] == MISSING
    assert read_steps(["The robot dances."])[0]["task"] == MISSING


def test_twist_holder_must_be_the_other_robot():
    tags = {"task": "twist", "action": "twist", "agent": "left robot", "object": "jar lid"}
    steps = _steps(tags)
    assert steps[0] == Step(StepKind.APPROACH_SIDE, "right robot")
    wrong = [Step(s.kind, "left robot") for s in steps]
    assert read_steps(render_steps(tags, wrong, seed=1).subtasks)[0]["agent"] == MISSING


def test_memory_keeps_outcomes_and_the_plan_numbers_the_steps():
    tags = PICK
    s = render_steps(tags, _steps(tags), seed=0)
    assert s.memory(1) == s.done[0]  # nothing changed yet: the last step
    assert s.memory(4) == " ".join(s.done[2:4])  # grasped, lifted; the reach and descent are dropped
    assert s.done[2].startswith("The left ") and " grasped the red mug" in s.done[2]
    assert plan_text(s.subtasks).splitlines() == [f"{i + 1}. {t}" for i, t in enumerate(s.subtasks)]
    assert render_steps(tags, _steps(tags), seed=0) == s and render_steps(tags, _steps(tags), seed=1) != s


def test_step_log_dates_steps_to_the_action_that_follows():
    log, states = StepLog(), iter(range(100))
    log.begin(StepKind.REACH, "left robot")
    log.stamp(0, lambda: next(states))
    log.stamp(1, lambda: next(states))  # nothing pending: no state read
    log.begin(StepKind.LOWER, "left robot")
    log.begin(StepKind.GRASP, "left robot")
    log.stamp(2, lambda: next(states))
    assert [(t, s.kind) for t, s in log.marks] == [
        (0, StepKind.REACH),
        (2, StepKind.LOWER),
        (2, StepKind.GRASP),
    ]
    assert log.states == [0, 1, 1]


@pytest.mark.parametrize("task", TASKS, ids=lambda t: t.value)
def test_task_steps_puts_each_robot_in_its_role(task):
    for tags in _tag_sets(task, 4):
        assert task_steps(task, tags.get("agent") or tags["agent1"]) == _steps(tags)
