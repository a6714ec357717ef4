"""Simulation speed: our servo fast path vs robosuite's stock OSC_POSE controller, on the same scene.

    python bench/sim_speed.py --episodes 5

Measures, in one run and one process: (0) pure control steps per second of the fast path; (1) control
steps per second and seconds per Pick episode (expert IK included) for physics only (`World.step`,
arms as MuJoCo position servos, one `mj_step(nstep=25)` per 20 Hz step);
(2) the same with a 128 px front-camera render at every control step; (3) robosuite's own
`env.step` with the stock OSC_POSE composite controller of the UR5e on the same compiled scene (same
objects), stepping the same number of control steps; (4) seconds per episode of the other tasks
(`--tasks`), physics only and with rendering, so Pour's particle cost is reported on its own line.
Prints JSON lines and the ratios.
Targets (issue): fast path >= 3x the stock step rate; <= 50 ms per 128 px frame.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from dataset_builder.episode import WorldPool, run_episode  # noqa: E402


def raw_steps(worlds: WorldPool, n_steps: int) -> dict:
    """Pure control steps of the fast path (a Pick scene, the same object as the stock run)."""
    w = worlds.get("pick")
    w.reset()
    w.place("mug", (0.0, 0.1), 0.0, "red")
    rng = np.random.default_rng(0)
    base = w.state()
    actions = base + rng.uniform(-0.05, 0.05, (n_steps, 14)).astype(np.float32)
    w.step(actions[0])
    t0 = time.perf_counter()
    for a in actions:
        w.step(a)
    wall = time.perf_counter() - t0
    return {"path": "servo World.step", "steps": n_steps, "steps_per_s": n_steps / wall}


def ours(worlds: WorldPool, episodes: int, render: bool, task: str = "pick") -> dict:
    """Whole episodes of `task` (expert planning included), optionally rendering every control step."""
    worlds.get(task)  # compiled before timing
    steps, wall, render_s = 0, 0.0, 0.0
    for k in range(episodes):
        t0 = time.perf_counter()
        ep = run_episode(worlds.get(task), task, 1000 + k, render=render)
        wall += time.perf_counter() - t0
        steps += len(ep.states)
        render_s += ep.timings["render_s"]
    out = {
        "task": task,
        "path": "servo+render" if render else "servo",
        "steps": steps,
        "steps_per_s": steps / wall,
        "s_per_episode": wall / episodes,
    }
    if render:
        out["ms_per_frame"] = 1000 * render_s / steps
    return out


def stock_osc(n_steps: int) -> dict:
    from robosuite.controllers import load_composite_controller_config

    from dataset_builder.tasks.base import GRASPABLE
    from dataset_builder.world.scene import BimanualTable

    ctrl = load_composite_controller_config(robot="UR5e")  # OSC_POSE arm + gripper
    env = BimanualTable(include=GRASPABLE, n_particles=0, controller_configs=ctrl)
    env.reset()
    # the same object on the table as in a Pick episode; the others parked like the fast path does
    sim = env.sim
    for i, name in enumerate(GRASPABLE):
        addr = sim.model.get_joint_qpos_addr(env.all_objects[name].joints[0])[0]
        sim.data.qpos[addr : addr + 7] = (
            (0.0, 0.1, 0.86, 1, 0, 0, 0) if i == 0 else (3 + i, 0, -2, 1, 0, 0, 0)
        )
    sim.forward()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, (n_steps, env.action_dim))
    env.step(actions[0])
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    wall = time.perf_counter() - t0
    env.close()
    return {"path": "robosuite OSC_POSE env.step", "steps": n_steps, "steps_per_s": n_steps / wall}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--tasks", default="exchange,twist,open,pour", help="tasks timed per episode")
    args = p.parse_args()
    worlds = WorldPool()
    for task in [t for t in args.tasks.split(",") if t]:  # seconds per episode of every task
        for render in (False, True):
            print(json.dumps(ours(worlds, args.episodes, render=render, task=task)), flush=True)
    fast = ours(worlds, args.episodes, render=False)
    print(json.dumps(fast), flush=True)
    rendered = ours(worlds, args.episodes, render=True)
    print(json.dumps(rendered), flush=True)
    raw = raw_steps(worlds, fast["steps"])
    print(json.dumps(raw), flush=True)
    worlds.close()
    stock = stock_osc(fast["steps"])
    stock["s_per_episode"] = fast["steps"] / args.episodes / stock["steps_per_s"]
    print(json.dumps(stock), flush=True)
    print(f"speedup_steps_vs_stock={raw['steps_per_s'] / stock['steps_per_s']:.2f}")
    print(f"speedup_episode_vs_stock_steps={fast['steps_per_s'] / stock['steps_per_s']:.2f}")
    print(f"ms_per_frame_128px={rendered['ms_per_frame']:.1f}")


if __name__ == "__main__":
    main()
