"""Per-episode seeds: episode i of a run with seed S is seeded from (S, i) alone.

So an episode's box position, start pose and policy noise do not depend on how
many episodes ran before it, in which worker, or on which machine.
"""

from __future__ import annotations

import numpy as np


def episode_seeds(seed: int, episode: int) -> tuple[int, np.random.Generator]:
    """The env's reset seed and the policy's generator for one episode."""
    env_seed = int(np.random.SeedSequence([seed, episode, 0]).generate_state(1)[0])
    return env_seed, np.random.default_rng(np.random.SeedSequence([seed, episode, 1]))


def episode_generator(seed: int, episode: int, stream: int) -> np.random.Generator:
    """Another independent generator for episode `episode` (stream >= 2: 0 and 1 are taken above)."""
    return np.random.default_rng(np.random.SeedSequence([seed, episode, stream]))
