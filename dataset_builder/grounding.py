"""Grounded visual questions about an episode's frames, answered from the simulator in lerobot's VQA shapes.

lerobot's annotation pipeline asks a VLM for ECoT-style grounded answers (bounding boxes, keypoints, counts,
attributes, spatial relations; the JSON shapes of its `prompts/vqa.txt`). Here the simulator answers them
exactly, at a few frames of each episode: the first frame (boxes), the expert's grasp (the grasping
gripper's keypoint), the step after it (an attribute of the grasped object), the task's key step (hand-over,
twist, put-down, tilt: a spatial relation), the last step (how many objects are in view) and the last frame
(boxes). At most one question per frame (lerobot's validator allows one per frame and camera).

Boxes come from the front camera's segmentation render from the poses the frame was rendered from
(`SceneGeometry.segment`, occlusion included), in pixel coordinates of the stored frames; an object is
detected when at least `MIN_PIXELS` of it are in view and its box holds its projected centre. Keypoints
project the grip sites (`SceneGeometry.grip_poses` of the recorded states).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from dataset_builder import features as F
from dataset_builder.language.lexicon import OBJECT_TERMS
from dataset_builder.language.schema import Agent, Task
from dataset_builder.language.steps import Step, StepKind
from dataset_builder.language.templates import slot_options
from dataset_builder.world.camera import mask_box

CAMERA = F.OBS_IMAGE
MIN_PIXELS = 4  # fewer visible pixels than this and an object counts as out of view
TOUCH = 0.025  # a subject's bottom this close to a reference's top (m) rests on it
NEAR = 0.12  # horizontal distance (m) within which "above" / "below" / "on" apply
TWIST_LID_HALF = 0.01  # the jar lid is 2 cm thick
GRASP_STEP = {
    Task.PICK: StepKind.GRASP,
    Task.EXCHANGE: StepKind.GRASP,
    Task.TWIST: StepKind.GRASP,
    Task.OPEN: StepKind.GRASP,
    Task.POUR: StepKind.GRASP_SIDE,
}
KEY_STEP = {
    Task.PICK: StepKind.HOLD,
    Task.EXCHANGE: StepKind.TAKE,
    Task.TWIST: StepKind.TWIST,
    Task.OPEN: StepKind.PUT_DOWN,
    Task.POUR: StepKind.POUR,
}


@dataclass(frozen=True)
class Thing:
    """Something the front camera can see.

    Attributes:
        label: Its name in answers (the lexicon's canonical words, with its colour where it has one).
        geoms: Its visual geom ids.
        body: The body whose origin is its centre.
        half: Half its height (m); 0 for a point such as a gripper.
    """

    label: str
    geoms: np.ndarray
    body: int
    half: float


def _whole(world, name: str, label: str) -> Thing:
    body = world.body(name)
    return Thing(label, body.visual_geoms, body.body, body.half_height)


def things(world, ep) -> list[Thing]:
    """The task's objects in an episode (the held one first), named from the episode's tags."""
    from dataset_builder.tasks.open import LID, PAN
    from dataset_builder.tasks.twist import JAR
    from policies_free_scripts.twist import LID_BODY

    tags, spec = ep.tags, ep.spec
    if ep.task in (Task.PICK, Task.EXCHANGE):
        return [_whole(world, spec.body, f"{tags['color']} {tags['object']}")]
    if ep.task is Task.POUR:
        bowl = slot_options(tags, "bowl")[0]
        return [
            _whole(world, spec.body, f"{tags['color1']} {tags['object1']}"),
            _whole(world, spec.bowl_body, bowl),
        ]
    if ep.task is Task.OPEN:
        return [_whole(world, LID, OBJECT_TERMS[tags["object"]][0]), _whole(world, PAN, PAN)]
    jar, lid = world.body(JAR), world.m.body(LID_BODY).id
    on_lid = world.m.geom_bodyid[jar.visual_geoms] == lid
    return [
        Thing(OBJECT_TERMS[tags["object"]][0], jar.visual_geoms[on_lid], lid, TWIST_LID_HALF),
        Thing("jar", jar.visual_geoms[~on_lid], jar.body, jar.half_height),
    ]


def frame_time(frame: int, fps: int) -> float:
    """A frame's timestamp exactly as the dataset stores it (float32 frame_index / fps)."""
    return float(np.float32(frame / fps))


def _anchors(ep, steps: list[tuple[int, Step]]) -> list[tuple[int, str, Step | None]]:
    """(frame, question type, step) of the questions, one per frame, in frame order.

    Each question wants a frame (in order of priority); one whose frame is taken moves to the next free
    frame after it, or else before it.
    """
    kinds = [s.kind for _, s in steps]
    last = len(ep.states) - 1
    wanted: list[tuple[int, str, Step | None]] = [(0, "bbox", None), (last, "bbox", None)]
    if GRASP_STEP[ep.task] in kinds:
        i = kinds.index(GRASP_STEP[ep.task])
        wanted.append((steps[i][0], "keypoint", steps[i][1]))
        if i + 1 < len(steps):
            wanted.append((steps[i + 1][0], "attribute", steps[i][1]))
    if KEY_STEP[ep.task] in kinds:
        i = kinds.index(KEY_STEP[ep.task])
        wanted.append((steps[i][0], "spatial", steps[i][1]))
    wanted.append(((steps[-1][0] + last) // 2, "count", None))
    out, used = [], set()
    for frame, kind, step in wanted:
        free = [f for f in range(frame, last + 1) if f not in used] or [
            f for f in range(frame, -1, -1) if f not in used
        ]
        if free:
            used.add(free[0])
            out.append((free[0], kind, step))
    return sorted(out, key=lambda a: a[0])


class Grounder:
    """Answers an episode's grounded questions in its world.

    Args:
        world: The `World` the episode ran in (its `geometry` renders the segmentation).
        ep: The recorded, successful `Episode`.
    """

    def __init__(self, world, ep):
        self.world, self.ep = world, ep
        self.geometry = world.geometry
        self.things = things(world, ep)
        self.size = world.camera_size

    def centres(self, frame: int) -> dict[str, list[float]]:
        """World position of each thing's centre at a frame."""
        pos = self.ep.poses[frame].body_xpos[[t.body for t in self.things]]
        return {t.label: [round(float(x), 6) for x in p] for t, p in zip(self.things, pos, strict=True)}

    def detections(self, frame: int) -> list[dict]:
        """The things in view at a frame, with their boxes (lerobot's bbox detections)."""
        seg = self.geometry.segment(self.ep.poses[frame])
        centres = self.centres(frame)
        out = []
        for t in self.things:
            mask = np.isin(seg, t.geoms)
            box = mask_box(mask)
            (u, v), _ = self.geometry.project(np.asarray(centres[t.label]))
            if (
                box is None
                or mask.sum() < MIN_PIXELS
                or not (box[0] <= u <= box[2] and box[1] <= v <= box[3])
            ):
                continue
            out.append({"label": t.label, "bbox_format": "xyxy", "bbox": list(box)})
        return out

    def keypoint(self, frame: int, side: str) -> list[float] | None:
        """The projected grip site of robot `side` at a frame (None outside the frame)."""
        pos, _ = self.geometry.grip_poses(self.ep.states[frame : frame + 1])
        (u, v), depth = self.geometry.project(pos[0, 0 if side == Agent.LEFT.value else 1])
        if depth <= 0 or not (0 <= u <= self.size and 0 <= v <= self.size):
            return None
        return [round(float(u), 1), round(float(v), 1)]

    def relation(self, frame: int, step: Step) -> dict:
        """A spatial relation at the key step: the held thing against what it meets there."""
        from dataset_builder.world.scene import TABLE_TOP_Z

        held = self.things[0]
        subject = np.asarray(self.centres(frame)[held.label])
        if self.ep.task is Task.PICK:
            ref, ref_label, ref_half, horizontal = np.array([0, 0, TABLE_TOP_Z]), "table", 0.0, 0.0
        elif self.ep.task is Task.EXCHANGE:
            side = 0 if step.agent == Agent.LEFT.value else 1
            ref = self.geometry.grip_poses(self.ep.states[frame : frame + 1])[0][0, side]
            ref_label, ref_half = f"{step.agent.split()[0]} gripper", 0.0
            horizontal = float(np.hypot(*(subject - ref)[:2]))
        else:
            other = self.things[1]
            ref, ref_label, ref_half = np.asarray(self.centres(frame)[other.label]), other.label, other.half
            horizontal = float(np.hypot(*(subject - ref)[:2]))
        bottom, top = subject[2] - held.half, subject[2] + held.half
        if horizontal > NEAR:
            rel = "near"
        elif abs(bottom - (ref[2] + ref_half)) <= TOUCH:
            rel = "on"
        elif bottom > ref[2] + ref_half:
            rel = "above"
        elif top < ref[2] - ref_half:
            rel = "below"
        else:
            rel = "near"
        return {"subject": held.label, "relation": rel, "object": ref_label}

    def question(self, frame: int, kind: str, step: Step | None) -> tuple[str, dict] | None:
        """(question, answer) of one type at a frame, or None when the frame cannot answer it."""
        held = self.things[0].label
        if kind == "bbox":
            found = self.detections(frame)
            return (
                ("Which objects are in view, and where? Give their bounding boxes.", {"detections": found})
                if found
                else None
            )
        if kind == "keypoint":
            point = self.keypoint(frame, step.agent)
            label = f"{step.agent.split()[0]} gripper"
            return (
                None
                if point is None
                else (f"Where is the {label}?", {"label": label, "point_format": "xy", "point": point})
            )
        if kind == "attribute":
            tags = self.ep.tags
            color = tags.get("color") or tags.get("color1")
            if color:
                name = held.removeprefix(color + " ")
                return f"What color is the {name}?", {"label": name, "attribute": "color", "value": color}
            return f"Which robot holds the {held}?", {
                "label": held,
                "attribute": "held by",
                "value": step.agent,
            }
        if kind == "spatial":
            answer = self.relation(frame, step)
            return f"Where is the {held} relative to the {answer['object']}?", answer
        seg = self.geometry.segment(self.ep.poses[frame])
        n = sum(int(np.isin(seg, t.geoms).sum() >= MIN_PIXELS) for t in self.things)
        return "How many objects are in view?", {"label": "object", "count": n}


def vqa_rows(world, ep, steps: list[tuple[int, Step]], fps: int) -> tuple[list[dict], dict[str, dict]]:
    """The episode's VQA event rows (staged, with timestamps) and the object centres at its box frames.

    Args:
        world: The world the episode ran in.
        ep: The successful `Episode` (with the `poses` of every frame).
        steps: Its steps with their first frames (`Episode.step_frames`).
        fps: The dataset's frame rate.

    Returns:
        (rows, {frame: {label: world centre}} of the frames with boxes).
    """
    g = Grounder(world, ep)
    rows, centres = [], {}
    for frame, kind, step in _anchors(ep, steps):
        qa = g.question(frame, kind, step)
        if qa is None:
            continue
        if kind == "bbox":
            centres[str(frame)] = g.centres(frame)
        t = frame_time(frame, fps)
        question, answer = qa
        for role, content in (("user", question), ("assistant", json.dumps(answer, sort_keys=True))):
            rows.append(
                {
                    "role": role,
                    "content": content,
                    "style": "vqa",
                    "timestamp": t,
                    "camera": CAMERA,
                    "tool_calls": None,
                }
            )
    return rows, centres
