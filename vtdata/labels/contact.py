"""Contact labels from the F/T stream: a hysteresis detector and the "contact next cycle" label.

Lee et al. (2019) train the representation to predict whether the end effector
will be in contact in the next control cycle. Here contact is read off the
wrist F/T sensor the policy also sees, so the label needs no privileged
simulator state and could be computed the same way on a real robot.

Input per frame t of an episode: the F/T window observed at t, (32, 6): the
last 32 readings at 1 kHz, oldest first, force (N, 3) then torque (N m, 3), of
the wrench the environment exerts on the tool, tared (zero without contact),
with about 0.05 N of Gaussian noise per sample. Windows of consecutive frames
are 50 ms apart, so each covers the last 32 ms of its 50 ms step; the detector
runs over the windows laid end to end ("the stream"), skipping the 18 ms gaps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ContactParams", "contact_from_ft", "contact_next", "agreement"]


@dataclass(frozen=True)
class ContactParams:
    """Thresholds of the contact detector.

    on_force: N, contact starts when the smoothed force magnitude exceeds it.
    off_force: N, contact ends when the smoothed magnitude drops below it
        (0 < off_force < on_force; the gap is the hysteresis band, which keeps
        a light, noisy contact from flickering).
    filter_samples: causal moving average of |F| over this many samples (>= 1),
        to reject single-sample noise spikes. The default 4 (4 ms) sees a 5 N
        step at 2.5 N after two samples and a 3 N one-sample spike at 0.75 N.
    """

    on_force: float = 2.0
    off_force: float = 1.0
    filter_samples: int = 4

    def __post_init__(self):
        for name in ("on_force", "off_force"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ValueError(f"{name} must be a number of newtons, got {value!r}")
            if not math.isfinite(value) or not value > 0:
                raise ValueError(f"{name} must be a finite force > 0 N, got {value!r}")
        if not self.off_force < self.on_force:
            raise ValueError(
                f"off_force must be < on_force, got off_force={self.off_force!r}, on_force={self.on_force!r}"
            )
        n = self.filter_samples
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"filter_samples must be an integer >= 1, got {n!r}")


def _smoothed_magnitude(ft_windows: np.ndarray, n: int) -> np.ndarray:
    """(T * S,) causal moving average of |F| (N) over the stream of windows laid end to end."""
    mag = np.linalg.norm(ft_windows[..., :3].astype(np.float64), axis=-1).reshape(-1)
    # The samples before the episode count as 0: the sensor is tared at reset, so 0 is
    # the no-contact reading, and a spike in the very first sample is filtered like any other.
    # Direct sums (a convolution), not differences of a running cumsum: no round-off drift
    # over long episodes, and sums of exactly representable forces stay exact.
    return np.convolve(mag, np.ones(n))[: mag.size] / n


def contact_from_ft(ft_windows: np.ndarray, params: ContactParams = ContactParams()) -> np.ndarray:
    """(T,) bool: whether contact is detected during each F/T window of one episode.

    ft_windows: (T, S, 6) float, the episode's windows in order (S = 32 samples
    at 1 kHz; force in N first, torque in N m after, which is not used).

    |F| per sample is smoothed by a causal moving average of filter_samples
    samples over the whole stream (zeros before the first sample), and a
    hysteresis state machine runs over the smoothed stream: it starts off,
    switches on where the value exceeds on_force (strictly), off where it
    drops below off_force (strictly), and otherwise keeps its state, across
    window boundaries too. A window is "in contact" if the state is on at any
    of its samples.
    """
    ft = np.asarray(ft_windows)
    if ft.ndim != 3 or ft.shape[2] != 6:
        raise ValueError(f"ft_windows must have shape (T, S, 6), got {ft.shape}")
    if ft.shape[0] == 0 or ft.shape[1] == 0:
        return np.zeros(ft.shape[0], dtype=bool)
    if not np.all(np.isfinite(ft[..., :3])):
        raise ValueError("ft_windows forces must be finite")
    s = _smoothed_magnitude(ft, params.filter_samples)
    # Vectorised hysteresis: +1 at samples that switch on, -1 at samples that switch off,
    # 0 elsewhere; the state at a sample is the last nonzero event at or before it.
    event = np.where(s > params.on_force, 1, np.where(s < params.off_force, -1, 0))
    idx = np.where(event != 0, np.arange(s.size), -1)
    last = np.maximum.accumulate(idx)
    on = (last >= 0) & (event[np.maximum(last, 0)] == 1)  # no event yet: the initial off state
    return on.reshape(ft.shape[0], ft.shape[1]).any(axis=1)


def contact_next(detected: np.ndarray) -> np.ndarray:
    """(T,) bool label: contact in the next control cycle.

    The label of frame t is detected[t + 1], the contact seen in the F/T window
    observed at t + 1, i.e. during the 50 ms cycle that follows the action taken
    at t. The last frame has no next cycle and takes detected[T - 1] (contact
    rarely changes within one cycle, so this is the best guess available).
    """
    detected = np.asarray(detected)
    if detected.ndim != 1 or detected.dtype != bool:
        raise ValueError(f"detected must be a 1-D bool array, got {detected.dtype} {detected.shape}")
    if detected.size == 0:
        return detected.copy()
    return np.concatenate((detected[1:], detected[-1:]))


def agreement(predicted: np.ndarray, truth: np.ndarray) -> dict:
    """How well a boolean label agrees with a reference (e.g. the simulator's contact flag).

    Returns a dict with the counts tp, fp, fn, tn, n (int) and accuracy,
    precision, recall, f1 (float). A ratio whose denominator is 0 is 1.0 when
    there is no error it could be about (fp = fn = 0: e.g. both labels have no
    positives, or both are empty) and 0.0 otherwise; f1 is 0.0 when precision
    and recall are both 0.
    """
    predicted = np.asarray(predicted)
    truth = np.asarray(truth)
    for name, a in (("predicted", predicted), ("truth", truth)):
        if a.ndim != 1 or a.dtype != bool:
            raise ValueError(f"{name} must be a 1-D bool array, got {a.dtype} {a.shape}")
    if predicted.shape != truth.shape:
        raise ValueError(f"predicted and truth must have the same length, got {predicted.size} and {truth.size}")
    tp = int(np.count_nonzero(predicted & truth))
    fp = int(np.count_nonzero(predicted & ~truth))
    fn = int(np.count_nonzero(~predicted & truth))
    tn = int(np.count_nonzero(~predicted & ~truth))
    n = tp + fp + fn + tn
    no_error = 1.0 if fp == 0 and fn == 0 else 0.0

    def ratio(num: int, den: int) -> float:
        return num / den if den else no_error

    precision = ratio(tp, tp + fp)
    recall = ratio(tp, tp + fn)
    f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    return {
        "tp": tp,
        "fp": fp,
        "fn": fn,
        "tn": tn,
        "n": n,
        "accuracy": ratio(tp + tn, n),
        "precision": precision,
        "recall": recall,
        "f1": f1,
    }
