"""The frozen encoder over a whole VecEnv: each step's K observations encoded as one batch.

:class:`vtrl.encoded_env.EncodedObservation` encodes inside each env, one observation at a time; this
wrapper sits on a VecEnv of raw cells (vt's training: a DummyVecEnv, vtrl.policy.make_vec_env) and encodes all K observations of a step in one forward pass in this process, plus the terminal
observations sb3 bootstraps truncated episodes from, as a second batch. Batching is what makes the encoder
cheap on a CPU: the 64 px model of the ablation costs about 1.7 ms an observation one at a time, about
0.6 ms in a batch of 8 (one core). z is the one-at-a-time z to float rounding (a batched convolution sums
in another order: about 3e-6 of a z of scale 7); a batch of one is bit for bit the same.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from .encoded_env import EncoderFeatures


class VecEncodedObservation(VecEnvWrapper):
    """`venv`'s dict observations replaced by z = `features` (an EncoderFeatures), ``Box(z_dim)`` per env.

    Raises EncoderMismatchError at construction when the cells cannot feed the encoder (a missing
    modality, another image size).
    """

    def __init__(self, venv: VecEnv, features: EncoderFeatures):
        features.check(venv.observation_space, "the vec env's cells")
        super().__init__(venv, observation_space=features.space)
        self.features = features

    @property
    def encoder(self):
        return self.features.encoder

    def reset(self) -> np.ndarray:
        return self.features.stacked(self.venv.reset())

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        z = self.features.stacked(obs)
        ended = [i for i, info in enumerate(infos) if "terminal_observation" in info]
        if ended:
            last = self.features.batch([infos[i]["terminal_observation"] for i in ended])
            for k, i in enumerate(ended):
                infos[i]["terminal_observation"] = last[k]
        return z, rewards, dones, infos
