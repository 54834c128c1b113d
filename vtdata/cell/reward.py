"""The staged reward of Lee et al. (2019) and the paper's outcome categories, as pure functions.

Both read s, the peg tip's position in the hole frame (origin at the centre of
the hole's mouth, world axes, metres); the target is (0, 0, -h_d), the bottom.

Reward (per 20 Hz step), with |s_xy| the tip's horizontal distance from the hole axis:

    completion  10                                    if aligned and h_d - |s_z| <= eps2 (s_z < 0)
    insertion   4 - 2 s_z / (h_d - eps2)  in [4, 6]   if aligned and s_z < -d_i
    alignment   2 - c_a |s_xy|            in [1, 2]   if aligned (|s_xy| <= eps1)
    reaching    c_r - c_r/2 (tanh(lam |s|) + tanh(lam |s_xy|))  otherwise, in (0, c_r]

The paper states the cases without constants and without requiring alignment for
insertion; here insertion and completion also need |s_xy| <= eps1, so that a
tip that slips down beside the box is not paid as if it were in the hole, and
insertion needs the tip d_i (insert_depth, 2 mm: the outcome's "inserted") below
the mouth: a peg resting on the box top across the hole's edge tilts a few tenths
of a millimetre into the mouth, and with d_i = 0 (vt before 0.2) that paid 4 per
step for sitting there - more than alignment ever pays, a trap in which the
learned policies stayed pressing on the edge.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RewardParams:
    """Constants of the staged reward (the paper publishes none; these are ours)."""

    c_r: float = 1.0  # reaching scale: at most c_r far from the hole
    lam: float = 10.0  # 1/m, reaching slope: tanh(10 * 0.1 m) = 0.76
    eps1: float = 0.01  # m, alignment radius around the hole axis
    c_a: float = 100.0  # 1/m, alignment slope: 2 at the axis, 1 at eps1
    eps2: float = 0.002  # m, completion tolerance above the hole bottom
    r_completion: float = 10.0  # reward of a completed insertion (the maximum per step)
    insert_depth: float = 0.002  # m, the tip this far below the mouth is paid as inserted (0: vt before 0.2)

    def __post_init__(self):
        for name in ("c_r", "lam", "eps1", "c_a", "eps2", "r_completion"):
            if not getattr(self, name) > 0:
                raise ValueError(f"reward parameter {name} must be > 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.insert_depth < 0.05:
            raise ValueError(f"reward parameter insert_depth must be in [0, 0.05) m, got {self.insert_depth!r}")


def staged_reward(s: np.ndarray, hole_depth: float, params: RewardParams = RewardParams()) -> float:
    """Reward for a peg tip at `s` (m, hole frame) in a hole `hole_depth` (m) deep."""
    sx, sy, sz = (float(v) for v in s)
    r_xy = math.hypot(sx, sy)
    aligned = r_xy <= params.eps1
    if aligned and sz < 0.0 and hole_depth - abs(sz) <= params.eps2:
        return params.r_completion
    if aligned and sz < -params.insert_depth:
        return 4.0 - 2.0 * sz / (hole_depth - params.eps2)
    if aligned:
        return 2.0 - params.c_a * r_xy
    r = math.sqrt(r_xy * r_xy + sz * sz)
    return params.c_r - params.c_r / 2.0 * (math.tanh(params.lam * r) + math.tanh(params.lam * r_xy))


class Outcome(enum.IntEnum):
    """The paper's evaluation categories, ordered by progress."""

    FAILED = 0  # the peg never reached the box
    TOUCHED = 1  # the peg touched the box but never went into the hole
    INSERTED = 2  # the peg went into the hole but did not reach the bottom
    COMPLETED = 3  # the peg reached the bottom of the hole

    @property
    def label(self) -> str:
        return self.name.lower()


OUTCOME_LABELS = tuple(o.label for o in Outcome)


@dataclass(frozen=True)
class OutcomeParams:
    """Thresholds of the outcome categories (m)."""

    inserted_depth: float = 0.002  # the tip is this far below the hole's mouth
    completion_tolerance: float = 0.002  # the tip is within this of the hole bottom (as eps2)


def instant_outcome(s: np.ndarray, touching_box: bool, hole_depth: float, hole_radius: float,
                    params: OutcomeParams = OutcomeParams()) -> Outcome:
    """Category of one instant: where the tip is and whether the peg touches the box.

    hole_radius: the hole's inscribed radius (m); a tip below the mouth but
    farther than this from the axis is outside the hole (beside the box).
    """
    sx, sy, sz = (float(v) for v in s)
    in_footprint = math.hypot(sx, sy) <= hole_radius
    if in_footprint and sz <= -(hole_depth - params.completion_tolerance):
        return Outcome.COMPLETED
    if in_footprint and sz <= -params.inserted_depth:
        return Outcome.INSERTED
    if touching_box:
        return Outcome.TOUCHED
    return Outcome.FAILED


def reward_percent(episode_return: float, steps_taken: int, max_steps: int, completed: bool,
                   params: RewardParams = RewardParams()) -> float:
    """Episode reward as % of the maximum achievable (r_completion at every one of max_steps).

    An episode that ends early on completion is credited r_completion for each
    step it did not need, as if the peg stayed at the bottom, so finishing sooner
    never scores lower.
    """
    credit = params.r_completion * (max_steps - steps_taken) if completed else 0.0
    return 100.0 * (episode_return + credit) / (params.r_completion * max_steps)
