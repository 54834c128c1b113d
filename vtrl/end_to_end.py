"""The end-to-end baseline (``vt train-policy --encoder end-to-end``): the paper's comparison.

The policy sees the raw observation and owns the encoder: the same architecture as the representation
(vtmodels encoders for rgb, depth, F/T and proprioception, concatenation fusion, z of ``Z_DIM``), randomly
initialized and trained by TRPO together with the policy's MLP - no self-supervision, no frozen weights.
It answers the paper's question "what does the two-stage method buy?" at the same TRPO budget.

* :class:`RawFeatures` / :class:`RawObservation`: the cell's observation as the float32 dict the
  policy's features extractor takes: rgb (3, S, S) in [0, 1], depth (1, S, S) m, ft (32, 6) / 10 N,
  proprio (13,) with the privileged state's fixed scales (position x 5, linear velocity x 10, the rest x 1).
  The rollout buffer holds these images (sb3's DictRolloutBuffer, float32: about 64 KB a step at 64 px).
* :class:`EndToEndExtractor`: an sb3 ``BaseFeaturesExtractor`` holding the encoders and the fusion; with
  ``MultiInputPolicy`` and ``share_features_extractor=True`` both the actor and the critic train it.

Cost: TRPO's conjugate gradient runs Hessian-vector products through the whole CNN, so an update costs
minutes on a CPU (``vt train-policy`` prints steps/s); that is the price the paper's frozen
representation avoids. :class:`EndToEndTRPO` takes the actor gradients in one backward pass (sb3-contrib
takes one per parameter tensor: 54 -> 33 s for a 128-step update here); sb3-contrib's
``sub_sampling_factor`` would cut more but does not take dict observations.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from sb3_contrib import TRPO
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

KIND = "end-to-end"
MODALITIES = ("rgb", "depth", "ft", "proprio")
Z_DIM = 128
FUSION = "concat"
FT_SCALE = 0.1  # ft x 0.1: N (and N m) / 10
PROPRIO_SCALE = np.array([5.0] * 3 + [10.0] * 3 + [1.0] * 7, np.float32)


def model_config(image_size: int) -> dict[str, Any]:
    """The end-to-end encoder's ModelConfig fields (what the checkpoint records)."""
    return {"modalities": list(MODALITIES), "fusion": FUSION, "z_dim": Z_DIM, "image_size": int(image_size)}


class RawFeatures:
    """The observation for an end-to-end policy: ``features(obs, info=None) -> dict`` of float32 arrays."""

    kind = KIND

    def __init__(self, image_size: int):
        s = int(image_size)
        self.image_size = s
        self.modalities = MODALITIES
        self.dim = Z_DIM
        self.space = gym.spaces.Dict({
            "rgb": gym.spaces.Box(0.0, 1.0, (3, s, s), np.float32),
            "depth": gym.spaces.Box(0.0, np.inf, (1, s, s), np.float32),
            "ft": gym.spaces.Box(-np.inf, np.inf, (32, 6), np.float32),
            "proprio": gym.spaces.Box(-np.inf, np.inf, (13,), np.float32),
        })

    def check(self, space: gym.spaces.Space, where: str = "the env") -> None:
        from .encoded_env import EncoderMismatchError, observation_image_size

        if not isinstance(space, gym.spaces.Dict) or not all(k in space.spaces for k in MODALITIES):
            raise EncoderMismatchError(f"the end-to-end policy needs the cell's rgb, depth, ft and proprio; {where} "
                                       f"has {list(getattr(space, 'spaces', {})) or type(space).__name__}")
        size = observation_image_size(space)
        if size != self.image_size:
            raise EncoderMismatchError(f"{where} renders {size} px images, the end-to-end policy was made for "
                                       f"{self.image_size} px: use --image-size {self.image_size}")

    def __call__(self, obs: dict, info: dict | None = None) -> dict[str, np.ndarray]:
        return {
            "rgb": np.ascontiguousarray(np.transpose(obs["rgb"], (2, 0, 1)), dtype=np.float32) / np.float32(255.0),
            "depth": np.ascontiguousarray(np.transpose(obs["depth"], (2, 0, 1)), dtype=np.float32),
            "ft": np.asarray(obs["ft"], np.float32) * np.float32(FT_SCALE),
            "proprio": np.asarray(obs["proprio"], np.float32) * PROPRIO_SCALE,
        }

    def describe(self) -> dict[str, Any]:
        return {"kind": KIND, **model_config(self.image_size), "ft_scale": FT_SCALE,
                "proprio_scale": PROPRIO_SCALE.tolist()}


class RawObservation(gym.ObservationWrapper):
    def __init__(self, env: gym.Env, features: RawFeatures):
        super().__init__(env)
        self.features = features
        features.check(env.observation_space)
        self.observation_space = features.space

    def observation(self, observation):
        return self.features(observation)


class EndToEndExtractor(BaseFeaturesExtractor):
    """rgb, depth, ft, proprio -> the representation's encoders -> concat fusion -> z (Z_DIM), all trainable."""

    def __init__(self, observation_space: gym.spaces.Dict, image_size: int):
        from torch import nn

        from vtmodels.fusion import ConcatFusion
        from vtmodels.model import ModelConfig, _build_encoder

        super().__init__(observation_space, features_dim=Z_DIM)
        config = ModelConfig(modalities=MODALITIES, fusion=FUSION, z_dim=Z_DIM, image_size=int(image_size))
        self.encoders = nn.ModuleDict({m: _build_encoder(m, config) for m in MODALITIES})
        self.fusion = ConcatFusion(len(MODALITIES), Z_DIM)

    def forward(self, observations: dict):
        codes = []
        for m in MODALITIES:
            out = self.encoders[m](observations[m])
            codes.append(out[0] if isinstance(out, tuple) else out)
        return self.fusion(codes)["z"]


def policy_kwargs(image_size: int, net_arch, log_std_init: float) -> dict[str, Any]:
    return dict(net_arch=dict(pi=list(net_arch), vf=list(net_arch)), log_std_init=log_std_init,
                features_extractor_class=EndToEndExtractor,
                features_extractor_kwargs=dict(image_size=int(image_size)), share_features_extractor=True)


class EndToEndTRPO(TRPO):
    """TRPO whose KL and surrogate gradients are taken for all actor parameters in one autograd call each.

    sb3-contrib differentiates the KL once per parameter tensor (fine for an MLP); with a CNN in the
    policy that is one backward pass through the CNN per tensor (about 40 here). The values are the same
    (the gradient of a scalar w.r.t. a list of tensors); the parameter selection is the same: every
    parameter whose name lacks "value" and that the KL depends on.
    """

    def _compute_actor_grad(self, kl_div, policy_objective):
        import torch as th

        params = [p for name, p in self.policy.named_parameters() if "value" not in name]
        kl_grads = th.autograd.grad(kl_div, params, create_graph=True, retain_graph=True, allow_unused=True)
        kept = [(p, g) for p, g in zip(params, kl_grads) if g is not None]
        actor_params = [p for p, _ in kept]
        objective_grads = th.autograd.grad(policy_objective, actor_params, retain_graph=True, allow_unused=True)
        grad_shape = [g.shape for _, g in kept]
        grad_kl = th.cat([g.reshape(-1) for _, g in kept])
        policy_objective_gradients = th.cat([(o if o is not None else th.zeros_like(p)).reshape(-1)
                                             for p, o in zip(actor_params, objective_grads)])
        return actor_params, policy_objective_gradients, grad_kl, grad_shape
