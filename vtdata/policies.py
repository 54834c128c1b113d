"""Scripted policies that drive the cell to make data: `random`, `heuristic` and `explore`.

A policy is reset once per episode with the episode's random generator and the
env's first `info`, then maps (observation, info) to an action: a tip
displacement in metres (world frame) within the env's max_displacement.
Both read only the observation plus what `info` reports of the cell: the hole
position (the simulator's ground truth, standing in for perception of the box
pose; the heuristic adds its own perception error) and, for the heuristic, the
impedance controller's goal.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

POLICY_NAMES = ("random", "heuristic", "explore")
COLLECT_POLICIES = (*POLICY_NAMES, "mixed")  # what `vt collect --policy` takes (mixed: random and heuristic)


@dataclass(frozen=True)
class RandomPolicyConfig:
    """Bounded random displacements with a drift towards the box, so that episodes make contact."""

    bias: float = 0.35  # share of each step that points at the hole (0: pure noise)
    smoothing: float = 0.6  # AR(1) coefficient of the noise: motions persist for a few steps


class RandomPolicy:
    def __init__(self, max_displacement: float, config: RandomPolicyConfig = RandomPolicyConfig()):
        self.max_displacement = max_displacement
        self.config = config
        self._noise = np.zeros(3)
        self._rng = np.random.default_rng(0)
        self._aim = np.zeros(3)

    def reset(self, rng: np.random.Generator, info: dict) -> None:
        self._rng = rng
        self._noise = np.zeros(3)
        # Aim somewhere on the box's top, not only at the hole: contact everywhere.
        self._aim = np.asarray(info["hole_pos"], float) + np.r_[rng.uniform(-0.03, 0.03, 2), 0.0]

    def act(self, obs: dict, info: dict) -> np.ndarray:
        c, d = self.config, self.max_displacement
        tip = obs["proprio"][:3].astype(float)
        self._noise = c.smoothing * self._noise + (1 - c.smoothing) * self._rng.uniform(-d, d, 3) * 2.0
        to_aim = self._aim - tip
        pull = to_aim / max(np.linalg.norm(to_aim), 1e-9) * d
        action = (1 - c.bias) * self._noise + c.bias * pull
        return np.clip(action, -d, d)


class Phase(enum.Enum):
    APPROACH = "approach"  # move above the (perceived) hole
    DESCEND = "descend"  # go down until contact or until the tip is in the hole
    SEARCH = "search"  # pressed on the box top: spiral around the perceived hole
    INSERT = "insert"  # in the hole: push down, let the walls guide x and y


@dataclass(frozen=True)
class HeuristicConfig:
    """Tuning of the scripted inserter (m, N)."""

    perception_noise: float = 0.001  # m, std of the error in the perceived hole position (x, y)
    hover: float = 0.02  # m, height above the hole's mouth to align at
    align_tolerance: float = 0.0015  # m, xy error to start descending
    descend_speed: float = 0.004  # m per step
    contact_force: float = 3.0  # N, |F_z| that means the peg is on something
    search_force: float = 7.0  # N, F_z held while searching (force-regulated goal, see _regulate)
    search_z_speed: float = 0.0003  # m per step of goal motion per unit of relative force error
    spiral_pitch: float = 0.0003  # m, radius gained per turn (< the clearance it must find)
    spiral_step: float = 0.0007  # m, arc length per step
    spiral_max_radius: float = 0.006  # m, restart the search beyond this (6 x perception_noise)
    inserted_depth: float = 0.003  # m, tip this far below the mouth counts as in the hole
    insert_speed: float = 0.003  # m per step, down while the peg slides freely
    insert_force: float = 30.0  # N, F_z at which the push down stops growing
    stall_steps: int = 10  # steps without 0.5 mm of progress in the hole before a wiggle
    wiggle_lift: float = 0.002  # m, how far a wiggle backs out


class HeuristicPolicy:
    """Reach above the hole, descend, search on contact with a spiral, insert."""

    def __init__(self, max_displacement: float, config: HeuristicConfig = HeuristicConfig()):
        self.max_displacement = max_displacement
        self.config = config
        self.phase = Phase.APPROACH
        self._hole = np.zeros(3)
        self._spiral_angle = 0.0
        self._best_z = math.inf
        self._stall = 0
        self._goal = None

    def reset(self, rng: np.random.Generator, info: dict) -> None:
        c = self.config
        self._hole = np.asarray(info["hole_pos"], float).copy()
        self._hole[:2] += rng.normal(0.0, c.perception_noise, 2)
        self.phase = Phase.APPROACH
        self._spiral_angle = 0.0
        self._best_z = math.inf
        self._stall = 0
        self._goal = None

    @staticmethod
    def _regulate(force_z: float, target: float, speed: float) -> float:
        """Goal motion along z that drives the measured F_z to `target` (N): down at `speed` (m per
        step) with no force, still at the target, up above it. The env's goal accumulates actions,
        so commanding "tip minus a depth" every step would press ever harder (up to the 10 mm goal
        lead, about 100 N); regulating on the F/T reading holds the force instead. The gain,
        speed / target, stays below 1 / (tip stiffness, about 10 N/mm) to keep the loop stable."""
        return -speed * float(np.clip((target - force_z) / target, -1.0, 1.0))

    def act(self, obs: dict, info: dict) -> np.ndarray:
        tip = obs["proprio"][:3].astype(float)
        self._goal = np.asarray(info["goal_pos"], float)
        return np.clip(self._act(tip, obs), -self.max_displacement, self.max_displacement)

    def _act(self, tip: np.ndarray, obs: dict) -> np.ndarray:
        """The displacement of the controller's goal (info["goal_pos"]): steering the goal rather
        than the tip lets x and y go to a point exactly, and stay compliant in the hole."""
        c = self.config
        force_z = float(np.mean(obs["ft"][-8:, 2]))
        hole = self._hole
        in_hole = tip[2] < hole[2] - c.inserted_depth and np.linalg.norm(tip[:2] - hole[:2]) < 0.015

        if in_hole:
            self.phase = Phase.INSERT
        if self.phase is Phase.APPROACH:
            target = hole + np.array([0.0, 0.0, c.hover])
            if np.linalg.norm(tip[:2] - hole[:2]) < c.align_tolerance and abs(tip[2] - target[2]) < 0.003:
                self.phase = Phase.DESCEND
            return target - self._goal
        if self.phase is Phase.DESCEND:
            if force_z > c.contact_force:
                self.phase = Phase.SEARCH
                self._spiral_angle = 0.0
            else:
                return np.r_[hole[:2] - self._goal[:2], -c.descend_speed]
        if self.phase is Phase.SEARCH:
            # Archimedean spiral r = pitch * angle / 2pi, constant arc length per step.
            r = c.spiral_pitch * self._spiral_angle / (2 * math.pi)
            self._spiral_angle += c.spiral_step / max(r, c.spiral_pitch)
            if r > c.spiral_max_radius:
                self._spiral_angle = 0.0
            target_xy = hole[:2] + r * np.array([math.cos(self._spiral_angle), math.sin(self._spiral_angle)])
            return np.r_[target_xy - self._goal[:2], self._regulate(force_z, c.search_force, c.search_z_speed)]
        # INSERT: push down with a bounded force; x and y follow the tip (the goal is put where
        # the walls hold the peg, so nothing presses it sideways into a jam). When the peg stops
        # going down anyway, back out a little and retry.
        if tip[2] < self._best_z - 0.0005:
            self._best_z = tip[2]
            self._stall = 0
        else:
            self._stall += 1
        a = np.r_[tip[:2] - self._goal[:2], 0.0]
        if self._stall >= c.stall_steps:
            self._stall = 0
            self._best_z = math.inf
            a[2] = c.wiggle_lift
        else:
            a[2] = self._regulate(force_z, c.insert_force, c.insert_speed)
        return a


@dataclass(frozen=True)
class ExploreConfig:
    """How long `explore` moves at random before the heuristic takes over (20 Hz steps)."""

    random_steps: tuple[int, int] = (0, 80)  # drawn uniformly per episode, both ends included


class ExplorePolicy:
    """Random motion for a random number of steps, then the heuristic inserts from wherever that left the
    peg. Its episodes visit the states a learning policy wanders through (away from the straight approach)
    and still end in the hole, so the robot's own completed insertions label every frame with where the
    hole is (vtdata.loader.hole_targets) - the random policy alone rarely completes, the heuristic alone
    only sees its own straight approach."""

    def __init__(self, max_displacement: float, config: ExploreConfig = ExploreConfig(), first=None):
        """`first`: what drives the first phase instead of the random policy (any object with ``reset(rng,
        info)`` and ``act(obs, info)``, e.g. a trained policy's vtrl.policy.PolicyRunner): the episodes then
        visit the states that policy goes to and still end in the hole (the heuristic takes over)."""
        self.max_displacement = max_displacement
        self.config = config
        self.random = RandomPolicy(max_displacement) if first is None else first
        self.heuristic = HeuristicPolicy(max_displacement)
        self.switch_at = 0
        self._t = 0

    def reset(self, rng: np.random.Generator, info: dict) -> None:
        lo, hi = self.config.random_steps
        self.switch_at = int(rng.integers(lo, hi + 1))
        self._t = 0
        self.random.reset(rng, info)
        self.heuristic.reset(rng, info)

    def act(self, obs: dict, info: dict) -> np.ndarray:
        self._t += 1
        if self._t <= self.switch_at:
            return self.random.act(obs, info)
        return self.heuristic.act(obs, info)


def make_policy(name: str, max_displacement: float):
    """A scripted policy by name."""
    if name == "random":
        return RandomPolicy(max_displacement)
    if name == "heuristic":
        return HeuristicPolicy(max_displacement)
    if name == "explore":
        return ExplorePolicy(max_displacement)
    raise ValueError(f"unknown scripted policy {name!r}; choose one of: {', '.join(POLICY_NAMES)}")
