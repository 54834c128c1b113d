"""vtdata: the MuJoCo cell, scripted policies, collection, labels and datasets.

Importing vtdata registers the gymnasium environment `vt/PegInsertion-v0`.
Rendering is headless: MUJOCO_GL defaults to "egl" (set it to "osmesa" to use
OSMesa instead) and must be chosen before mujoco is first imported.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402

ENV_ID = "vt/PegInsertion-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="vtdata.cell.env:PegInsertionEnv", max_episode_steps=None)

__all__ = ["ENV_ID"]
