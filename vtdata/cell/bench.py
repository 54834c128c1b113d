"""`vt bench env`: env steps/s with the full observation, next to its floor, measured in one run.

The floor is the same work with no Python around it: the physics steps the env
took (replayed from the torques its controller chose, 5 physics steps per
`mj_step` call) and the same RGB-D render per step. env / floor is the share
of time the env spends on everything else (controller, F/T window, contacts,
observation, reward).
"""

from __future__ import annotations

import os
import time

import mujoco
import numpy as np

from vtdata.cell.env import CONTROL_PER_STEP, PHYSICS_PER_CONTROL, PegInsertionEnv
from vtdata.policies import make_policy


def pin_to_one_core() -> int | None:
    """Restrict this process (and the GL rasterizer's threads) to one CPU; returns the core or None."""
    os.environ["LP_NUM_THREADS"] = "1"  # llvmpipe: read when the first GL context is made
    try:
        core = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {core})
        return core
    except (AttributeError, OSError):
        return None


def bench_env(peg: str = "square", steps: int = 300, seed: int = 0, image_size: int = 128,
              policy: str = "heuristic", repeats: int = 5) -> dict:
    """Time `steps` env steps and then their floor, `repeats` times.

    Each env run is paired with the floor run right after it (same episode,
    same physics), and the reported figures are the medians over the pairs,
    so a slow moment of the machine hits both sides of a ratio alike.
    """
    # One long episode that keeps the peg in contact after insertion: the physics
    # cost of contact is part of what is measured.
    env = PegInsertionEnv(peg=peg, image_size=image_size, max_steps=steps, terminate_on_completion=False)
    pol = make_policy(policy, env.config.max_displacement)
    m, d = env.model, env.data
    env_times, floor_times = [], []
    for r in range(repeats):
        obs, info = env.reset(seed=seed + r)
        pol.reset(np.random.default_rng(seed + r), info)
        start_state = _save_state(m, d)
        torques: list[np.ndarray] = []
        env.controller_log = torques
        elapsed = 0.0  # env.step only: the scripted policy's time is not the env's
        for _ in range(steps):
            action = pol.act(obs, info)
            t0 = time.perf_counter()
            obs, _, terminated, truncated, info = env.step(action)
            elapsed += time.perf_counter() - t0
            if terminated or truncated:
                break
        env_times.append((elapsed, len(torques) // CONTROL_PER_STEP))
        env.controller_log = None

        _load_state(m, d, start_state)
        renderer = env.renderer
        t0 = time.perf_counter()
        for i, tau in enumerate(torques):
            d.ctrl[:] = tau
            mujoco.mj_step(m, d, PHYSICS_PER_CONTROL)
            if i % CONTROL_PER_STEP == CONTROL_PER_STEP - 1:
                renderer.render(d)
        floor_times.append((time.perf_counter() - t0, len(torques) // CONTROL_PER_STEP))
    env.close()
    env_rate = float(np.median([n / t for t, n in env_times]))
    floor_rate = float(np.median([n / t for t, n in floor_times]))
    ratio = float(np.median([te / tf for (te, _), (tf, _) in zip(env_times, floor_times)]))
    return {
        "peg": peg,
        "image_size": image_size,
        "policy": policy,
        "steps_per_run": env_times[0][1],
        "repeats": repeats,
        "env_steps_per_s": round(env_rate, 1),
        "floor_steps_per_s": round(floor_rate, 1),
        "env_over_floor": round(ratio, 3),  # env time / floor time for the same steps
    }


def _save_state(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state, spec)
    return state


def _load_state(m: mujoco.MjModel, d: mujoco.MjData, state: np.ndarray) -> None:
    mujoco.mj_setState(m, d, state, mujoco.mjtState.mjSTATE_INTEGRATION)
    mujoco.mj_forward(m, d)
