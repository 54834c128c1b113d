"""Time-misaligned partners for the self-supervised "are vision and touch aligned?" task.

Lee et al. (2019) train the representation to tell whether the images and the
haptic/proprioceptive inputs come from the same moment. Every frame t gets one
deterministic partner frame t + shift in the same episode: the misaligned
sample pairs frame t's images with the partner's F/T and proprioception, the
aligned sample pairs frame t with itself. One of each per frame keeps the two
classes balanced by construction.

Frames with no partner (no other frame of the episode at least min_shift steps
away: every frame of an episode shorter than min_shift + 1 frames, and the
middle frames of one shorter than 2 * min_shift frames) get partner -1 and
shift 0; training skips their misaligned sample (and, to stay balanced, may
skip their aligned one too).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["AlignmentParams", "episode_partners", "misaligned_partners"]

NO_PARTNER = -1


def _is_int(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


@dataclass(frozen=True)
class AlignmentParams:
    """How far (in 20 Hz control steps) a misaligned partner lies from its frame.

    min_shift: steps, >= 1; at 50 ms per step the default 2 is 100 ms, enough
        for the haptic signal to differ visibly from the aligned one.
    max_shift: steps, >= min_shift (default 10, 0.5 s).
    seed: int >= 0, combined with each episode's index to seed its draws.
    min_distance_mm: float >= 0 (default 0: off). When > 0 a partner's end-effector
        (tip) must be at least this far from the frame's, so that the misaligned
        pair is physically distinguishable (the released code rejected partners
        closer than 6 cm). A drawn partner that is too close is replaced by one
        drawn uniformly among the frames min_shift..max_shift steps away that are
        far enough, else among all such frames of the episode at least
        min_shift away, else the frame has no partner. Needs the tip positions.
    """

    min_shift: int = 2
    max_shift: int = 10
    seed: int = 0
    min_distance_mm: float = 0.0

    def __post_init__(self):
        for name in ("min_shift", "max_shift", "seed"):
            if not _is_int(getattr(self, name)):
                raise ValueError(f"{name} must be an integer, got {getattr(self, name)!r}")
        if not 1 <= self.min_shift <= self.max_shift:
            raise ValueError(
                f"need 1 <= min_shift <= max_shift, got min_shift={self.min_shift}, max_shift={self.max_shift}"
            )
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        d = self.min_distance_mm
        if isinstance(d, bool) or not isinstance(d, (int, float, np.integer, np.floating)) or not np.isfinite(d) \
                or d < 0:
            raise ValueError(f"min_distance_mm must be a finite number >= 0, got {d!r}")


def episode_partners(length: int, params: AlignmentParams = AlignmentParams(),
                     episode_index: int = 0, tips=None) -> tuple[np.ndarray, np.ndarray]:
    """(partner, shift), each (length,) int64, for one episode, in frame indices local to it.

    Each frame t draws |shift| uniformly from [min_shift, max_shift] and a sign
    (+ or -, each with probability 1/2) from numpy's default generator seeded
    with (params.seed, episode_index): all magnitudes for the episode first,
    then all signs. If t + shift leaves [0, length), the sign is flipped; if the
    other direction does not fit either, the shift becomes the largest one in
    [min_shift, max_shift] that fits, on the side with more room (the drawn
    side on a tie). Frames with no frame at least min_shift away get
    partner -1 and shift 0. With params.min_distance_mm > 0, `tips` (length, 3)
    end-effector positions in metres are required and too-close partners are
    redrawn (see AlignmentParams) from a second generator seeded with
    (params.seed, episode_index, 1).
    """
    if not _is_int(length) or length < 0:
        raise ValueError(f"episode length must be an integer >= 0, got {length!r}")
    if not _is_int(episode_index) or episode_index < 0:
        raise ValueError(f"episode_index must be an integer >= 0, got {episode_index!r}")
    length = int(length)
    rng = np.random.default_rng([params.seed, int(episode_index)])
    mag = rng.integers(params.min_shift, params.max_shift + 1, size=length, dtype=np.int64)
    sign = np.where(rng.integers(0, 2, size=length) == 1, 1, -1).astype(np.int64)

    t = np.arange(length, dtype=np.int64)
    room_fwd = length - 1 - t  # frames available after t
    room_back = t  # frames available before t
    fits_drawn = np.where(sign > 0, mag <= room_fwd, mag <= room_back)
    fits_flip = np.where(sign > 0, mag <= room_back, mag <= room_fwd)
    shift = np.where(fits_drawn, sign * mag, np.where(fits_flip, -sign * mag, 0))

    # Neither direction fits the drawn magnitude: the largest shift that fits at all.
    neither = ~fits_drawn & ~fits_flip
    room = np.maximum(room_fwd, room_back)
    side = np.where(room_fwd > room_back, 1, np.where(room_fwd < room_back, -1, sign))
    fallback = side * np.minimum(params.max_shift, room)
    has_partner = room >= params.min_shift
    shift = np.where(neither, np.where(has_partner, fallback, 0), shift)

    partner = np.where(has_partner, t + shift, NO_PARTNER).astype(np.int64)
    shift = np.where(has_partner, shift, 0).astype(np.int64)
    if params.min_distance_mm > 0:
        partner, shift = _far_enough(partner, shift, params, episode_index, tips)
    return partner, shift


def _far_enough(partner: np.ndarray, shift: np.ndarray, params: AlignmentParams, episode_index: int,
                tips) -> tuple[np.ndarray, np.ndarray]:
    length = partner.shape[0]
    if tips is None:
        raise ValueError("min_distance_mm > 0 needs the end-effector positions (tips) of the episode")
    tips = np.asarray(tips, dtype=np.float64)
    if tips.shape != (length, 3):
        raise ValueError(f"tips must be ({length}, 3) positions in metres, got shape {tips.shape}")
    limit = params.min_distance_mm / 1000.0
    rng = np.random.default_rng([params.seed, int(episode_index), 1])
    partner, shift = partner.copy(), shift.copy()
    t_all = np.arange(length)
    for t in range(length):
        p = partner[t]
        if p >= 0 and np.linalg.norm(tips[p] - tips[t]) >= limit:
            continue
        gap = np.abs(t_all - t)
        far = (gap >= params.min_shift) & (np.linalg.norm(tips - tips[t], axis=1) >= limit)
        near = far & (gap <= params.max_shift)
        pool = np.flatnonzero(near if near.any() else far)
        if pool.size:
            choice = int(pool[rng.integers(pool.size)])
            partner[t], shift[t] = choice, choice - t
        else:
            partner[t], shift[t] = NO_PARTNER, 0
    return partner, shift


def misaligned_partners(episode_lengths, params: AlignmentParams = AlignmentParams(),
                        episode_indices=None, tips=None) -> tuple[np.ndarray, np.ndarray]:
    """(partner, shift), each (N,) int64 with N = sum(episode_lengths), in global frame indices.

    Episodes are laid end to end: frame t of episode e has global index
    sum(episode_lengths[:e]) + t, and partner = own global index + shift
    (partner -1, shift 0 where there is no partner; see episode_partners).

    episode_indices: (E,) distinct integers >= 0, the episodes' indices in the
    dataset (default 0..E-1). An episode's draws depend only on params.seed,
    its own index and its length, never on the other episodes, so a dataset
    merged from shards gets the same partners as if labelled in one go,
    provided each shard passes its episodes' dataset-wide indices.

    tips: (N, 3) end-effector positions in metres, in the same global order;
    needed only when params.min_distance_mm > 0.
    """
    lengths = np.asarray(episode_lengths)
    if lengths.ndim != 1 or (lengths.size and not np.issubdtype(lengths.dtype, np.integer)):
        raise ValueError(f"episode_lengths must be a 1-D sequence of integers, got {lengths!r}")
    if lengths.size and lengths.min() < 0:
        raise ValueError(f"episode_lengths must be >= 0, got {lengths.tolist()}")
    if episode_indices is None:
        indices = np.arange(lengths.size)
    else:
        indices = np.asarray(episode_indices)
        if indices.shape != lengths.shape or (indices.size and not np.issubdtype(indices.dtype, np.integer)):
            raise ValueError(
                f"episode_indices must be {lengths.size} integers (one per episode), got {indices!r}"
            )
        if indices.size and indices.min() < 0:
            raise ValueError(f"episode_indices must be >= 0, got {indices.tolist()}")
        if np.unique(indices).size != indices.size:
            # Two episodes with one index would share their random draws.
            raise ValueError(f"episode_indices must be distinct, got {indices.tolist()}")
    partners, shifts = [np.zeros(0, dtype=np.int64)], [np.zeros(0, dtype=np.int64)]
    offset = 0
    if tips is not None:
        tips = np.asarray(tips, dtype=np.float64)
        if tips.shape != (int(lengths.sum()), 3):
            raise ValueError(f"tips must be ({int(lengths.sum())}, 3), got shape {tips.shape}")
    for length, index in zip(lengths.tolist(), indices.tolist()):
        p, s = episode_partners(length, params, index,
                                None if tips is None else tips[offset:offset + length])
        partners.append(np.where(p >= 0, p + offset, NO_PARTNER))
        shifts.append(s)
        offset += length
    return np.concatenate(partners).astype(np.int64), np.concatenate(shifts).astype(np.int64)
