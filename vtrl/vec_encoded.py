"""The frozen encoder over the training envs of one process, overlapped with the simulation.

With ``vec_env="dummy"`` (vtrl.policy.make_vec_env) all training cells step one after another in this
process, as in sb3's DummyVecEnv, and their observations go to the frozen encoder on a second thread in two
halves: the first half's observations are encoded as one batch while the second half simulates and renders
(MuJoCo and the TorchScript-traced encoder both run without holding the GIL), then the second half's, in
this thread (nothing is left to overlap it with; with one env that is all of it). On a
machine with a core to spare, half the encoding leaves the critical path and the rest runs batched (the 64 px
model: about 1.8 ms an observation one at a time, 0.7-1.0 ms in batches of 4-8). Measured on the 2-core CPU
(16 envs): TRPO loop / bare env 0.77-0.84 in five runs, against 0.76 with all of the encoding after the
step (batched, not overlapped) and 0.72-0.74 one observation at a time on the thread.

z is the one-at-a-time z to float rounding (a batched convolution sums in another order: about 3e-6 of a z
of scale 7); with one env it is bit for bit the same. sb3 sees a VecEnv with ``Box(z_dim)`` observations;
the terminal observations it bootstraps truncated episodes from are encoded too.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Callable

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

from .encoded_env import EncoderFeatures


class EncodedDummyVecEnv(DummyVecEnv):
    """A DummyVecEnv of raw cells (dict observations) whose observations sb3 gets as z = `features` (an
    EncoderFeatures): the first half of the envs (rounded up) encoded as one batch on a background thread as
    soon as they have stepped, the rest in this thread after the last one.

    Raises EncoderMismatchError at construction when the cells cannot feed the encoder (a missing
    modality, another image size).
    """

    def __init__(self, env_fns: list[Callable[[], gym.Env]], features: EncoderFeatures):
        super().__init__(env_fns)
        features.check(self.observation_space, "the training cells")
        self.features = features
        self.observation_space = features.space
        self.chunk = -(-self.num_envs // 2)  # envs in the batch encoded while the others step
        self._encoder = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vt-encode")
        self._waiting: list = []  # (env index, observation, whether it starts an episode) not yet submitted
        self._jobs: list = []  # (env indices, future of their z)
        self._resetting = False

    @property
    def encoder(self):
        return self.features.encoder

    def _submit(self) -> None:
        if self._waiting:
            index, observations, starts = zip(*self._waiting)
            self._jobs.append((index, self._encoder.submit(self.features.batch, list(observations), index, starts)))
            self._waiting = []

    def _save_obs(self, env_idx: int, obs) -> None:  # called by DummyVecEnv's step_wait / reset, env by env
        # an episode starts at a reset, and after a step that ended one (DummyVecEnv resets that env at once)
        self._waiting.append((env_idx, obs, self._resetting or bool(self.buf_dones[env_idx])))
        if len(self._waiting) >= self.chunk and env_idx < self.num_envs - 1:
            self._submit()

    def _obs_from_buf(self) -> np.ndarray:
        z = np.empty((self.num_envs, self.features.dim), np.float32)
        if self._waiting:  # the last envs' observations: nothing left to overlap with, encode them here
            index, observations, starts = zip(*self._waiting)
            z[list(index)] = self.features.batch(list(observations), index, starts)
            self._waiting = []
        for index, job in self._jobs:
            z[list(index)] = job.result()
        self._jobs = []
        return z

    def reset(self):
        self._resetting = True
        try:
            return super().reset()
        finally:
            self._resetting = False

    def step_wait(self):
        z, rewards, dones, infos = super().step_wait()
        for i, info in enumerate(infos):
            if "terminal_observation" in info:  # its episode's last frame (the env has begun the next)
                info["terminal_observation"] = self.features.batch([info["terminal_observation"]], [i],
                                                                   ended=True)[0]
        return z, rewards, dones, infos

    def close(self) -> None:
        self._encoder.shutdown(wait=True)
        super().close()
