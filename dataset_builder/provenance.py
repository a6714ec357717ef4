"""The provenance of a recording (`meta/robodesc.json`) and the checks that a dataset may be added to.

The provenance holds enough to regenerate any episode from its seed (robomimic-style env meta): package
versions, the `RecordConfig`, the seed scheme, the scene's physics and the condition. A dataset (or a
shard) is only ever added to by a recorder of the same settings and the same physics; anything else is
refused with the settings that differ, before anything is written.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from dataset_builder import features as F
from dataset_builder import seeding
from dataset_builder.language.schema import Task
from dataset_builder.record_config import CONTROL_HZ, RecordConfig, RecordError, RecordMismatchError
from dataset_builder.tasks import TASKS

FORMAT = "robodesc/1"
# Datasets whose provenance names no integrator were stepped by robosuite's, before the switch to Euler.
LEGACY_INTEGRATOR = "implicitfast"
# The settings that decide what the episodes are: a dataset is added to only under the same ones.
SETTINGS = ("tasks", "seed", "split", "camera_size", "fps", "objects", "colors", "repo_id", "first_slot")


def integrator_of(prov: dict) -> str:
    """The MuJoCo integrator that stepped the episodes of a dataset with provenance `prov`."""
    return prov.get("scene", {}).get("integrator", LEGACY_INTEGRATOR)


def read_provenance(root: Path) -> dict:
    """The provenance of the dataset at `root`.

    Raises:
        RecordError: The file is missing or not valid JSON (named).
    """
    path = root / "meta" / F.PROVENANCE_FILE
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise RecordError(f"{path} cannot be read ({type(e).__name__}: {e}). Nothing was changed.") from None


def comparable_settings(record_config: dict) -> dict:
    """The settings of a `RecordConfig` (as a dict) that two recordings must share to be one dataset."""
    # datasets recorded before conditions existed are standard ones; before particle carrying, simulated
    return {k: record_config.get(k) for k in SETTINGS} | {
        "condition": record_config.get("condition") or "standard",
        "carry_particles": record_config.get("carry_particles", False),
        "failure_rate": record_config.get("failure_rate", 0.0),  # datasets before failures: none
        "language": record_config.get("language", True),  # datasets before `--language`: with it
    }


def check_same_settings(root: Path, prov: dict, cfg: RecordConfig) -> None:
    """Refuses to add to a dataset (or shard) recorded with other settings, naming each.

    Raises:
        RecordMismatchError: A setting of `SETTINGS` (or the condition, or particle carrying) differs.
    """
    mine, theirs = comparable_settings(vars(cfg)), comparable_settings(prov.get("record_config", {}))
    diff = [f"--{k} {theirs.get(k)} (this command: {v})" for k, v in mine.items() if theirs.get(k) != v]
    if diff:
        raise RecordMismatchError(
            f"--root {root} holds a dataset recorded with other settings: {', '.join(diff)}; "
            "use another --root. Nothing was changed."
        )


def check_same_physics(root: Path, prov: dict) -> None:
    """Refuses to add to a dataset (or shard) of other physics: another integrator or task timestep.

    Raises:
        RecordMismatchError: The provenance `prov` of `root` names another integrator than `sim.INTEGRATOR`,
            or a task's timestep other than its `substeps` give.
    """
    from dataset_builder.world import sim

    theirs = integrator_of(prov)
    if theirs != sim.INTEGRATOR:
        raise RecordMismatchError(
            f"{root} holds episodes simulated with MuJoCo's {theirs!r} integrator; this recorder steps "
            f"{sim.INTEGRATOR!r}, so adding to it would mix two physics in one dataset. Use another "
            "--root. Nothing was changed."
        )
    mine = {t.value: round(sim.timestep_of(TASKS[t].substeps) * 1000, 4) for t in TASKS}
    theirs_ms = {k: round(v * 1000, 4) for k, v in prov.get("scene", {}).get("timestep", {}).items()}
    other = {k: (v, mine[k]) for k, v in theirs_ms.items() if k in mine and v != mine[k]}
    if other:
        raise RecordMismatchError(
            f"{root} holds episodes stepped at other physics timesteps (ms, theirs and this recorder's: "
            f"{other}), so adding to it would mix two physics in one dataset. Use another --root. "
            "Nothing was changed."
        )


def check_codec_of(root: Path) -> dict:
    """Refuses a dataset (or shard) whose camera is in a codec this recorder does not write.

    Returns:
        Its meta/info.json.

    Raises:
        RecordError: Its meta/info.json cannot be read.
        RecordMismatchError: Its camera is in a codec this recorder does not write.
    """
    path = root / "meta" / "info.json"
    try:
        info = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise RecordError(f"{path} cannot be read ({type(e).__name__}: {e}). Nothing was changed.") from None
    try:
        F.check_codec(info)
    except (KeyError, ValueError) as e:
        raise RecordMismatchError(
            f"{root} cannot be added to: {e}. Use another --root. Nothing was changed."
        ) from None
    return info


def video_encoder_of(root: Path):
    """The encoder that continues the camera video of the dataset (or shard) at `root` in its own codec.

    Raises:
        RecordError: See `check_codec_of`.
    """
    return F.encoder_for(check_codec_of(root))


def check_can_add(root: Path, cfg: RecordConfig) -> dict:
    """Checks that the dataset (or shard) at `root` may be added to by `cfg`; returns its provenance.

    Raises:
        RecordError: Its provenance cannot be read.
        RecordMismatchError: Other physics, other settings or a camera codec this recorder does not write.
    """
    prov = read_provenance(root)
    check_same_physics(root, prov)
    check_codec_of(root)
    check_same_settings(root, prov, cfg)
    return prov


def pour_particles(cfg: RecordConfig) -> dict | None:
    """How Pour's particles were simulated (for the card), or None without Pour."""
    if Task.POUR not in cfg.task_list():
        return None
    from dataset_builder.tasks.pour import N_PARTICLES

    return {"n": N_PARTICLES, "carried_until_tilt": cfg.carry_particles}


def _versions() -> dict[str, str]:
    import importlib.metadata as md

    def version(pkg: str) -> str:
        try:
            return md.version(pkg)
        except md.PackageNotFoundError:
            return "unknown"

    return {p: version(p) for p in ("robodesc", "robosuite", "mujoco", "lerobot", "numpy")}


def _record_config(cfg: RecordConfig) -> dict:
    """The config as provenance keeps it.

    A recording without failures names no failure rate, and one with language names no `language`: its
    provenance is byte for byte what it was before either existed.
    """
    out = vars(cfg) | {"tasks_resolved": [t.value for t in cfg.task_list()]}
    if not out.get("failure_rate"):
        out.pop("failure_rate", None)
    if out.get("language", True):
        out.pop("language", None)
    return out


def write_provenance(root: Path, cfg: RecordConfig, episodes_done: int, next_slot: int) -> None:
    """Writes meta/robodesc.json (atomically: a kill mid-write leaves the previous file)."""
    from dataset_builder import conditions as C
    from dataset_builder.tasks.base import JITTER, LOCATION_XY
    from dataset_builder.world import sim

    prov = {
        "format": FORMAT,
        "versions": _versions(),
        "record_config": _record_config(cfg),
        "seeding": seeding.describe() | {"split_offset": seeding.split_offset(cfg.split, cfg.condition)},
        "scene": {
            "control_hz": CONTROL_HZ,
            "timestep": {t.value: sim.timestep_of(TASKS[t].substeps) for t in cfg.task_list()},
            "integrator": sim.INTEGRATOR,
            "record_every": CONTROL_HZ // cfg.fps,
            "locations_xy": {k.value: v for k, v in LOCATION_XY.items()},
            "location_jitter": JITTER,
            "pour_particles": pour_particles(cfg),
        },
        "condition": C.describe(cfg.condition, cfg.split),
        "episodes_done": episodes_done,
        "next_slot": next_slot,
        "python": sys.version.split()[0],
    }
    path = root / "meta" / F.PROVENANCE_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(prov, indent=2))
    tmp.replace(path)
