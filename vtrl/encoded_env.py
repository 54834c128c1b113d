"""What a policy sees: the cell's observation encoded by a frozen representation, or a privileged state.

Two feature maps, each usable as a gymnasium wrapper (for training, inside a VecEnv) and as a plain
function of (observation, info) (for evaluation with :mod:`vtrl.evaluation`, which drives the unwrapped
cell):

* :class:`EncoderFeatures` / :class:`EncodedObservation` - the observation dict (rgb (S, S, 3) uint8,
  depth (S, S, 1) m, ft (32, 6), proprio (13,)) goes through a :class:`vtmodels.train.FrozenEncoder`
  under ``torch.no_grad`` in eval mode and comes out as z, a ``Box(z_dim)`` float32 vector. The encoder
  runs once per env step and its weights never change: TRPO differentiates every policy parameter, so a
  frozen encoder must sit outside the policy (sb3-contrib's TRPO fails on parameters without gradients);
  the rollout buffer holds z. At construction the env must provide every modality the encoder was trained
  on, and its image size must be the encoder's (no silent resizing of what the policy sees).
* :class:`PrivilegedFeatures` / :class:`PrivilegedState` (``--encoder none``) - the upper-bound baseline:
  a 25-d low-dimensional state with simulator ground truth a real robot would not have, namely
  (each with a fixed scale, listed in ``PRIVILEGED_LAYOUT``)

  ====================  ====  ========  ===================================================
  part                  size  scale     meaning
  ====================  ====  ========  ===================================================
  peg_in_hole           3     x 20      peg tip in the hole frame (m): the exact hole pose
  goal_minus_tip        3     x 100     controller goal minus tip (m)
  tip_velocity          3     x 10      tip linear velocity (m/s), from proprio
  tip_quaternion        4     x 1       tip orientation (w, x, y, z), from proprio
  tip_angular_velocity  3     x 1       tip angular velocity (rad/s), from proprio
  tip_position          3     x 5       tip position (m, world), from proprio
  force_torque_mean     6     / 10      mean of the 32-sample F/T window (N, N m)
  ====================  ====  ========  ===================================================

  No image is rendered into it, but the cell still renders (its observation always has images); use a
  small ``image_size`` for speed.

The end-to-end baseline (the encoder trained together with the policy) is vtrl.end_to_end.RawFeatures.
"""

from __future__ import annotations

import math
import os
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

VISION = ("rgb", "depth")
VEC_ENVS = ("subproc", "dummy", "grouped")  # how several training envs run: PolicyConfig.vec_env, policy.make_vec_env

PRIVILEGED_LAYOUT: tuple[tuple[str, int, float], ...] = (
    ("peg_in_hole", 3, 20.0),
    ("goal_minus_tip", 3, 100.0),
    ("tip_velocity", 3, 10.0),
    ("tip_quaternion", 4, 1.0),
    ("tip_angular_velocity", 3, 1.0),
    ("tip_position", 3, 5.0),
    ("force_torque_mean", 6, 0.1),
)
PRIVILEGED_DIM = sum(n for _, n, _ in PRIVILEGED_LAYOUT)


class EncoderMismatchError(ValueError):
    """An env whose observation cannot feed the encoder (a missing modality, another image size)."""


def observation_image_size(space: gym.spaces.Space) -> int | None:
    """The side of the (square) images of a cell observation space, None without images."""
    if not isinstance(space, gym.spaces.Dict):
        return None
    for key in VISION:
        if key in space.spaces:
            return int(space.spaces[key].shape[0])
    return None


def check_encoder_for_space(config, space: gym.spaces.Space, where: str = "the env",
                            tactile_size: tuple[int, int] | None = None) -> None:
    """EncoderMismatchError naming the modality / size and the fix, unless `space` can feed `config`
    (`tactile_size`: the taxel rows and columns the encoder was trained on, when it uses tactile)."""
    if not isinstance(space, gym.spaces.Dict):
        raise EncoderMismatchError(f"{where} has a {type(space).__name__} observation; the encoder needs the cell's "
                                   f"dict observation (rgb, depth, ft, proprio): wrap the raw vt/PegInsertion-v0")
    modalities = tuple(config.modalities)
    have = list(space.spaces)
    missing = [m for m in modalities if m not in space.spaces]
    if missing:
        raise EncoderMismatchError(
            f"the encoder uses the modalit{'ies' if len(missing) > 1 else 'y'} {', '.join(map(repr, missing))} but "
            f"{where}'s observation has only {', '.join(map(repr, have))}; give the policy an encoder trained "
            f"without {', '.join(missing)} (`vt train-repr --modalities ...`) or an env that provides "
            f"{'them' if len(missing) > 1 else 'it'}"
            + (" (tactile: a cell made with tactile=True)" if "tactile" in missing else ""))
    if any(m in VISION for m in modalities):
        size = observation_image_size(space)
        if size != config.image_size:
            raise EncoderMismatchError(
                f"{where} renders {size} px images but the encoder was trained on {config.image_size} px images; "
                f"make the cell with image_size={config.image_size} (--image-size {config.image_size}) or use an "
                f"encoder trained at {size} px")
    for m in modalities:
        sub = space.spaces[m]
        want = {"ft": (32, 6), "proprio": (config.proprio_dim,),
                "tactile": (2, 3, *tactile_size) if tactile_size else None}.get(m)
        if want is not None and tuple(sub.shape) != want:
            raise EncoderMismatchError(f"{where}'s {m!r} observation is {tuple(sub.shape)}, the encoder needs {want}")


def as_encoder_batches(observations: list[dict], modalities) -> dict:
    """Cell observations (rgb (S, S, 3) uint8, depth (S, S, 1) m, ft (32, 6), proprio (13,), tactile
    (2, 3, R, C)) stacked into the FrozenEncoder's batch: rgb (K, 3, S, S) in [0, 1], depth (K, 1, S, S) m,
    the rest as float32, raw (the encoder normalizes). Every tensor is fresh, with the standard strides (a
    size-1 axis's included): oneDNN, and the traces FrozenEncoder makes, pick kernels by strides, and z must
    not depend on how a batch was assembled (a zero-stride view gave z 3e-6 off)."""
    import torch

    out = {}
    for m in modalities:
        x = torch.from_numpy(np.stack([np.asarray(o[m]) for o in observations]))
        if m == "rgb":
            x = x.permute(0, 3, 1, 2).float().div_(255.0)
        elif m == "depth":
            x = x.permute(0, 3, 1, 2).float()
        else:
            x = x.float()
        out[m] = x.clone(memory_format=torch.contiguous_format)
    return out


NORMALIZATION_FILE = "z_normalization.json"
PROPRIO_SIZE = 13  # the cell's proprio observation (vtdata.cell.env.PROPRIO_DIM)
HOLE_ESTIMATE_SIZE = 3  # EncoderFeatures(hole_estimate=True): the hole head's offset (x, y, z)
FT_MEAN_SIZE = 6  # EncoderFeatures(ft=True): the mean of the F/T window (force N, torque N m)
Z_CLIP = 10.0


def principal_components(z, k: int) -> dict[str, Any]:
    """The `k` leading principal components of the rows of `z` ((N, D)), each dimension standardized first:
    ``{"mean", "std"}`` (D,) (spreads floored at 1e-3), ``"vectors"`` (k, D) orthonormal, largest variance first,
    each signed so that its entry of largest magnitude is positive (one answer for one data set), and
    ``"explained"`` (k,): the share of the standardized variance each carries. Projecting a row:
    ``((row - mean) / std) @ vectors.T``."""
    z = np.asarray(z, np.float64)
    if z.ndim != 2:
        raise ValueError(f"principal_components takes an (N, D) array, got shape {z.shape}")
    n, d = z.shape
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= min(n, d):
        raise ValueError(f"principal_components: k must be a whole number in [1, min(N, D) = {min(n, d)}], got {k!r}")
    mean = z.mean(axis=0)
    std = np.maximum(z.std(axis=0), 1e-3)
    _, s, vt = np.linalg.svd((z - mean) / std, full_matrices=False)
    vectors = vt[:k]
    vectors = vectors * np.sign(vectors[np.arange(k), np.abs(vectors).argmax(axis=1)])[:, None]
    power = s ** 2
    return {"mean": mean, "std": std, "vectors": vectors,
            "explained": power[:k] / power.sum() if power.sum() > 0 else np.zeros(k)}


def project(z, mean, std, vectors) -> np.ndarray:
    """Rows of z ((N, D)) on principal components (:func:`principal_components`' mean, std, vectors): (N, k)."""
    return ((z - mean) / std) @ vectors.T


def read_normalization(directory) -> dict | None:
    """The z standardization stored next to an encoder copy (``z_normalization.json``), or None."""
    import json
    from pathlib import Path

    path = Path(directory) / NORMALIZATION_FILE
    if not path.is_file():
        return None
    d = json.loads(path.read_text(encoding="utf-8"))
    return {"mean": np.asarray(d["mean"], np.float32), "std": np.asarray(d["std"], np.float32),
            **{k: v for k, v in d.items() if k not in ("mean", "std")}}


class HoleMemory:
    """Where the hole is, remembered over an episode: the encoder's per-frame hole estimate (the offset from
    the tip to the hole's bottom) plus the tip's own position is an estimate of where the hole is in the
    world, and the box does not move during an episode. The memory averages those world estimates over the
    episode's frames so far in which the wrist F/T sensor detects no contact (the labels' detector on the
    frame's window), and gives the policy that mean minus the tip's current position: an estimate that the
    frames pressing on the box, in which the arm hides the box and the estimate is worst, do not move.
    Before the first frame without contact it gives the frame's own estimate. All of it comes from the
    robot's own sensors (camera, F/T, kinematics).

    One memory per slot (a training env's index); :meth:`start` begins a slot's new episode. ``ended=True``
    in :meth:`update`: the frame is the last of the slot's previous episode (a VecEnv's terminal
    observation, encoded after the next episode began), scored on that episode's memory, which it leaves
    unchanged. The vec envs pass each observation's slot and whether it starts an episode
    (:meth:`EncoderFeatures.batch`).
    """

    def __init__(self):
        self._sum: dict[int, np.ndarray] = {}
        self._count: dict[int, int] = {}
        self._ended: dict[int, tuple[np.ndarray, int]] = {}

    def start(self, slot: int = 0) -> None:
        self._ended[slot] = (self._sum.get(slot, np.zeros(3)), self._count.get(slot, 0))
        self._sum[slot], self._count[slot] = np.zeros(3), 0

    def update(self, slot: int, tip, offset, free: bool, ended: bool = False) -> np.ndarray:
        """The remembered offset (3,) from `tip` (m, world) to the hole for this frame; `offset` is the frame's
        own estimate (m), `free` whether the F/T sensor detects no contact in it."""
        tip = np.asarray(tip, np.float64)
        offset = np.asarray(offset, np.float64)
        if ended:
            total, n = self._ended.get(slot, (np.zeros(3), 0))
            total = total.copy()
        else:
            if slot not in self._sum:
                self._sum[slot], self._count[slot] = np.zeros(3), 0
            total, n = self._sum[slot], self._count[slot]
        if free:
            total += tip + offset
            n += 1
        if not ended:
            self._count[slot] = n
        return total / n - tip if n else offset


CONTACT_STEPS_SCALE = 20  # the contact_steps feature's unit: 20 control steps, one second at 20 Hz
# contact_form: how the count is given to the policy. "seconds": steps / CONTACT_STEPS_SCALE (0 .. the clip, 10);
# "bounded": 1 - exp(-steps / CONTACT_STEPS_SCALE), in [0, 1) like the standardized parts' unit scale (0.63 after
# one second of pressing, 0.95 after three)
CONTACT_FORMS = ("seconds", "bounded")


def contact_feature(steps, form: str = "seconds"):
    """The contact_steps feature of a count of frames in a row in contact, in the given CONTACT_FORMS form."""
    if form == "bounded":
        return 1.0 - np.exp(-np.asarray(steps, np.float64) / CONTACT_STEPS_SCALE)
    return np.asarray(steps, np.float64) / CONTACT_STEPS_SCALE


def check_contact_form(form, contact_steps) -> str:
    if form not in CONTACT_FORMS:
        raise ValueError(f"contact_form must be one of {', '.join(CONTACT_FORMS)} (--contact-steps FORM), got {form!r}")
    if form != "seconds" and not contact_steps:
        raise ValueError(f"contact_form {form!r} is how the steps in contact are given to the policy: it needs "
                         f"contact_steps (--contact-steps {form})")
    return form


class ContactCounter:
    """How long the peg has pressed without a break: per slot, the number of consecutive frames up to this one
    whose F/T window is in contact (:func:`ft_contacts`, the robot's own wrist sensor), 0 on a frame without
    contact. A memoryless deterministic policy that presses beside the hole sees the same observation each
    step and sends the same action, so it stays there; this count changes each step it presses, so the
    policy can act on having pressed for long.

    :meth:`start` begins a slot's episode; ``ended=True`` in :meth:`update` scores a frame on the slot's
    previous episode and leaves the count unchanged (a VecEnv's terminal observation), as in
    :class:`HoleMemory`.
    """

    def __init__(self):
        self._count: dict[int, int] = {}
        self._ended: dict[int, int] = {}

    def start(self, slot: int = 0) -> None:
        self._ended[slot] = self._count.get(slot, 0)
        self._count[slot] = 0

    def update(self, slot: int, contact: bool, ended: bool = False) -> int:
        """The count of consecutive frames in contact, this one included."""
        n = self._ended.get(slot, 0) if ended else self._count.get(slot, 0)
        n = n + 1 if contact else 0
        if not ended:
            self._count[slot] = n
        return n


def ft_contacts(ft_windows, params=None) -> np.ndarray:
    """(N,) bool: whether the labels' contact thresholds (vtdata.labels.contact.ContactParams, default) find
    contact in each of N frames' F/T windows ((N, S, 6)), each window on its own.

    This is contact_from_ft on a one-window episode: |F| smoothed by the causal moving average from zeros,
    and a window in contact where the smoothed force exceeds on_force. It is not the labels' detector on the
    episode: that one runs over the episode's windows as one stream, so its hysteresis keeps a contact on
    while the force stays above off_force (1 N); here a press held between 1 and 2 N counts as free.
    """
    from vtdata.labels.contact import ContactParams

    params = params or ContactParams()
    ft = np.asarray(ft_windows, np.float64)
    if ft.ndim != 3 or ft.shape[2] != 6:
        raise ValueError(f"ft_windows must have shape (N, S, 6), got {ft.shape}")
    mag = np.linalg.norm(ft[..., :3], axis=-1)
    n, samples = params.filter_samples, mag.shape[1]
    padded = np.pad(mag, ((0, 0), (n - 1, 0)))
    smoothed = sum(padded[:, k:k + samples] for k in range(n)) / n
    return smoothed.max(axis=1, initial=0.0) > params.on_force


def ft_contact(ft_window) -> bool:
    """Whether one frame's F/T window ((S, 6)) is in contact, as :func:`ft_contacts` decides."""
    return bool(ft_contacts(np.asarray(ft_window)[None])[0])


class EncoderFeatures:
    """The frozen encoder as a feature map: ``features(obs, info=None) -> z`` ((z_dim,) float32).

    `encoder` is a FrozenEncoder or the directory of a representation checkpoint (``vt train-repr --out``).
    `normalization` ({"mean", "std"} arrays of z_dim): z is standardized, ``clip((z - mean) / std, +-10)``,
    so the policy's Tanh MLP sees inputs of unit scale (raw z of a trained encoder has per-dimension means
    up to about 10 and spreads of 0.2-3.5). When `encoder` is a directory holding ``z_normalization.json``
    (a policy's encoder copy), that file is used unless `normalization` is given.

    `proprio` (vt's option, off by default): the features are z followed by the raw proprioception (13: the
    tip's position, velocity, orientation and angular velocity, the robot's own kinematics), standardized
    together. z carries the tip's position only to about 1.6 mm (the probe's R^2 0.999 of the height over a
    100 mm range), coarser than the hole's 1 mm clearance.

    `hole_estimate` (vt's option, off by default; an encoder trained with ``hole_weight``): the features end
    with the encoder's own hole head on z, the hindsight hole offset it predicts (3 numbers, where the hole's
    bottom is relative to the tip, in units of 5 cm), standardized with the rest. The head is part of the
    frozen representation and learned from the robot's own completed insertions only; the policy gets the
    estimate in the form the privileged state gives the truth, so a policy need not learn to decode z first.

    `hole_memory` (with `hole_estimate`): those 3 numbers are the episode's remembered estimate instead of the
    frame's (:class:`HoleMemory`). The features then keep state per env: :meth:`batch` takes each
    observation's slot and whether it starts an episode, :meth:`reset_memory` starts a slot's episode. Calling
    the features on one observation (``features(obs)``) is refused then: it names no slot.

    `ft` (vt's option, off by default): the features also hold the mean of the frame's F/T window (6: force
    and torque, the robot's own wrist sensor, as the privileged state's ``force_torque_mean`` part), after
    the proprioception and before the hole estimate, standardized with the rest. z encodes the F/T window
    among its 128 dimensions; this gives the policy the contact forces its haptic search acts on directly.

    `z_components` (vt's option, 0 = off): z is replaced by its that many leading principal components
    (:func:`principal_components`, fitted by the policy's training on the same random-action frames whose
    features give the standardization, and stored with it as its ``"projection"``), so a policy sees a few
    numbers of z instead of its z_dim beside the other parts. The projection is then part of the
    normalization: :meth:`set_projection`, or the ``z_normalization.json`` of a policy's encoder copy.

    `z` (on by default): off, the features leave z itself out and keep only the parts beside it (the raw
    proprioception, the F/T mean and/or the hole estimate, which the encoder still computes from z): a
    control that says what z's own dimensions add to, or cost, a policy that has the estimate.

    `contact_steps` (vt's option, off by default): the features end with one number, the frames in a row so far
    in which the wrist F/T sensor detects contact (:class:`ContactCounter`), in seconds (CONTACT_STEPS_SCALE
    steps a unit): a short history that a memoryless policy lacks. It is not standardized (its mean 0 and
    spread 1 are fixed, whatever the random-action frames say, where contact is short), and the clip at
    Z_CLIP caps it at 10 s. Like hole_memory it keeps state per env (:meth:`batch`'s slots and starts).
    `contact_form` "bounded" gives it as 1 - exp(-seconds) instead, in [0, 1) (:func:`contact_feature`).

    The order of the parts: z, proprioception, F/T mean, hole estimate, contact steps (those that are on).
    """

    kind = "encoder"

    def __init__(self, encoder, device: str = "cpu", normalization: dict | None = None, proprio: bool = False,
                 hole_estimate: bool = False, hole_memory: bool = False, z: bool = True, ft: bool = False,
                 z_components: int = 0, contact_steps: bool = False, contact_form: str = "seconds"):
        from vtmodels.train import FrozenEncoder

        self.with_z = bool(z)
        if not self.with_z and not (proprio or hole_estimate or ft):
            raise ValueError("features without z (without_z, --without-z) keep only what goes beside z: they need "
                             "with_proprio (--with-proprio), with_ft (--with-ft) or with_hole_estimate "
                             "(--with-hole-estimate)")
        self.proprio = bool(proprio)
        self.ft = bool(ft)
        self.hole_estimate = bool(hole_estimate)
        self.hole_memory = bool(hole_memory)
        if self.hole_memory and not self.hole_estimate:
            raise ValueError("hole_memory (--hole-memory) remembers the encoder's hole estimate: it needs "
                             "with_hole_estimate (--with-hole-estimate) too")
        self.memory = HoleMemory() if self.hole_memory else None
        if not isinstance(contact_steps, (bool, np.bool_)):
            raise ValueError(f"contact_steps (--contact-steps) must be true or false, got {contact_steps!r}")
        self.contact_steps = bool(contact_steps)
        self.contact_form = check_contact_form(contact_form, self.contact_steps)
        self.counter = ContactCounter() if self.contact_steps else None
        if isinstance(z_components, bool) or not isinstance(z_components, (int, np.integer)) or z_components < 0:
            raise ValueError(f"z_components (--z-components) must be a whole number >= 0, got {z_components!r}")
        self.z_components = int(z_components)
        if self.z_components and not self.with_z:
            raise ValueError("z_components (--z-components) projects z onto its leading principal components: it "
                             "cannot go with without_z (--without-z), which leaves z out")
        if isinstance(encoder, (str, os.PathLike)):
            if normalization is None:
                normalization = read_normalization(encoder)
            encoder = FrozenEncoder(encoder)
        self.encoder = encoder.to(device)
        self.encoder.eval()
        self.encoder.traced = str(device) == "cpu"  # one observation at a time: 2.17 -> 1.59 ms traced (64 px)
        for p in self.encoder.parameters():
            p.requires_grad_(False)
        self.config = encoder.config
        self.modalities = tuple(encoder.config.modalities)
        self.z_dim = int(encoder.z_dim)
        if self.hole_estimate and getattr(encoder.model, "hole_head", None) is None:
            raise EncoderMismatchError("the policy's features take the encoder's hole estimate (with_hole_estimate, "
                                       "--with-hole-estimate) but this encoder has no hole head: train one with "
                                       "--hole-weight W (ModelConfig.hole_weight), or leave the option off")
        if self.z_components > self.z_dim:
            raise EncoderMismatchError(f"z_components (--z-components) {self.z_components} is more than this "
                                       f"encoder's z_dim {self.z_dim}: choose at most {self.z_dim}")
        self.dim = ((self.z_components or self.z_dim) if self.with_z else 0) + (PROPRIO_SIZE if self.proprio else 0) \
            + (FT_MEAN_SIZE if self.ft else 0) + (HOLE_ESTIMATE_SIZE if self.hole_estimate else 0) \
            + (1 if self.contact_steps else 0)
        self.space = gym.spaces.Box(-np.inf, np.inf, (self.dim,), np.float32)
        self.normalization = None
        self.projection = None
        if normalization is not None:
            self.use_normalization(normalization)

    @property
    def stateful(self) -> bool:
        """Whether the features keep state per env (hole_memory, contact_steps): :meth:`batch` with slots."""
        return self.memory is not None or self.counter is not None

    def fixed_scale(self) -> np.ndarray:
        """(dim,) bool: the parts that keep their own scale (mean 0, spread 1) instead of a fitted one."""
        fixed = np.zeros(self.dim, bool)
        if self.contact_steps:
            fixed[-1] = True
        return fixed

    def use_normalization(self, normalization: dict) -> None:
        """A stored standardization (``z_normalization.json``'s mean, std and, with z_components, projection)."""
        if normalization.get("projection") is not None:
            self.set_projection(normalization["projection"])
        elif self.z_components:
            raise ValueError(f"features with z_components {self.z_components} need their projection, and this "
                             f"normalization has none (a policy trained without --z-components?)")
        self.set_normalization(normalization["mean"], normalization["std"])

    def set_projection(self, projection: dict) -> None:
        """z's principal components (:func:`principal_components`' mean, std and vectors) for z_components."""
        vectors = np.asarray(projection["vectors"], np.float32)
        if not self.z_components:
            raise ValueError(f"this normalization projects z onto {len(vectors)} principal components: build the "
                             f"features with z_components={len(vectors)} (the policy's --z-components)")
        mean = np.asarray(projection["mean"], np.float32).reshape(-1)
        std = np.asarray(projection["std"], np.float32).reshape(-1)
        if vectors.shape != (self.z_components, self.z_dim) or mean.shape != (self.z_dim,) \
                or std.shape != (self.z_dim,) or not np.all(std > 0):
            raise ValueError(f"z's projection must be {self.z_components} vectors of {self.z_dim} with {self.z_dim} "
                             f"means and positive spreads, got {vectors.shape}, {mean.shape} / {std.shape}")
        self.projection = (mean, std, vectors)

    def set_normalization(self, mean, std) -> None:
        mean = np.asarray(mean, np.float32).reshape(-1)
        std = np.asarray(std, np.float32).reshape(-1)
        if mean.shape != (self.dim,) or std.shape != (self.dim,) or not np.all(std > 0):
            raise ValueError(f"z normalization must be {self.dim} means and {self.dim} positive spreads, got "
                             f"{mean.shape} / {std.shape}")
        self.normalization = (mean, std)

    def check(self, space: gym.spaces.Space, where: str = "the env") -> None:
        size = (self.encoder.metadata or {}).get("tactile_size")
        check_encoder_for_space(self.config, space, where, tuple(size) if size else None)
        needs = {"proprio": "the raw proprioception beside z (with_proprio, --with-proprio)"} if self.proprio else {}
        if self.hole_estimate:  # the tip's position for the head, and the F/T window for the memory's contact gate
            needs.setdefault("proprio", "the tip's position for the hole estimate (with_hole_estimate)")
        if self.hole_memory:
            needs["ft"] = "the F/T window for the hole memory's contact gate (hole_memory, --hole-memory)"
        if self.ft:
            needs["ft"] = "the F/T window's mean (with_ft, --with-ft)"
        if self.contact_steps:
            needs.setdefault("ft", "the F/T window for the steps in contact (contact_steps, --contact-steps)")
        for key, what in needs.items():
            if not isinstance(space, gym.spaces.Dict) or key not in space.spaces:
                raise EncoderMismatchError(f"the policy's features take {what} but {where} has no {key} observation: "
                                           f"use the cell's full observation, or leave the option off")

    def __call__(self, obs: dict, info: dict | None = None) -> np.ndarray:
        if self.stateful:
            raise ValueError("features with hole_memory or contact_steps keep one memory per env: call batch(observations, "
                             "slots, starts), which names each observation's env and episode start")
        return self.batch([obs])[0]

    def reset_memory(self, slot: int) -> None:
        """With hole_memory or contact_steps: `slot` starts a new episode."""
        if self.memory is not None:
            self.memory.start(slot)
        if self.counter is not None:
            self.counter.start(slot)

    def batch(self, observations: list[dict], slots=None, starts=None, ended: bool = False,
              raw: bool = False) -> np.ndarray:
        """z of several observations, encoded as one batch: (len(observations), dim). With hole_memory:
        `slots` are the observations' envs (default 0, 1, ...), `starts` whether each is an episode's first
        (default none), `ended` that they are terminal observations (HoleMemory.update). `raw`: the parts
        unstandardized and z whole (not projected): what the normalization (and the projection) is fitted on."""
        import torch

        proprio = np.stack([np.asarray(o["proprio"], np.float32) for o in observations]) \
            if self.proprio or self.hole_estimate else None
        windows = np.stack([np.asarray(o["ft"]) for o in observations]) \
            if self.ft or self.stateful else None  # (N, 32, 6): the F/T mean, the memory's and counter's contact gate
        with torch.no_grad():
            zt = self.encoder(as_encoder_batches(observations, self.modalities))
            hole = None
            if self.hole_estimate:  # the tip's own position, for a world-frame head
                hole = self.encoder.model.hole_offset(zt, torch.from_numpy(proprio[:, :3]))
        z = zt.detach().cpu().numpy().astype(np.float32, copy=False)
        if not self.with_z:
            z = z[:, :0]
        elif self.z_components and not raw:
            if self.projection is None:
                raise ValueError(f"features with z_components {self.z_components} need their projection "
                                 f"(set_projection; a policy's training fits it with its z normalization)")
            z = project(z, *self.projection).astype(np.float32, copy=False)
        if self.proprio:
            z = np.concatenate([z, proprio], axis=1)
        if self.ft:
            z = np.concatenate([z, windows.astype(np.float32, copy=False).mean(axis=1)], axis=1)
        counts = None
        if hole is not None:
            hole = hole.detach().cpu().numpy().astype(np.float32, copy=False)
        if self.stateful:
            hole, counts = self._per_env_parts(windows, proprio, hole, slots, starts, ended)
        if hole is not None:
            z = np.concatenate([z, hole], axis=1)
        if counts is not None:
            z = np.concatenate([z, counts[:, None]], axis=1)
        if self.normalization is not None and not raw:
            mean, std = self.normalization
            z = np.clip((z - mean) / std, -Z_CLIP, Z_CLIP).astype(np.float32, copy=False)
        return z

    def _per_env_parts(self, windows, proprio, hole, slots, starts, ended):
        """The parts that keep state per env, frame by frame in order: the remembered hole estimate (with
        hole_memory: replaces the frame's `hole`) and the steps in contact (with contact_steps; else None).
        One contact test of the F/T windows serves both."""
        from vtmodels.losses import TOUCH_SCALE_M

        n = len(windows)
        slots = range(n) if slots is None else slots
        starts = [False] * n if starts is None else starts
        contact = ft_contacts(windows)
        if self.memory is not None:
            offsets = hole.astype(np.float64) * TOUCH_SCALE_M
            tips = proprio[:, :3].astype(np.float64)
            hole = np.empty_like(hole)
        counts = np.empty(n, np.int64) if self.counter is not None else None
        for i, (slot, start) in enumerate(zip(slots, starts)):
            slot = int(slot)
            if start and not ended:
                self.reset_memory(slot)
            if self.memory is not None:
                hole[i] = self.memory.update(slot, tips[i], offsets[i], not contact[i], ended=ended) / TOUCH_SCALE_M
            if counts is not None:
                counts[i] = self.counter.update(slot, bool(contact[i]), ended=ended)
        if counts is not None:
            counts = contact_feature(counts, self.contact_form).astype(np.float32)
        return hole, counts

    def describe(self) -> dict[str, Any]:
        out = {"kind": "encoder", "modalities": list(self.modalities), "z_dim": self.z_dim,
               "image_size": int(self.config.image_size), "normalized": self.normalization is not None}
        if self.proprio:
            out["proprio"] = True
        if self.hole_estimate:
            out["hole_estimate"] = True
        if self.hole_memory:
            out["hole_memory"] = True
        if self.ft:
            out["ft_mean"] = True
        if not self.with_z:
            out["z"] = False
        if self.z_components:
            out["z_components"] = self.z_components
        if self.contact_steps:
            out["contact_steps"] = True
            if self.contact_form != "seconds":
                out["contact_form"] = self.contact_form
        return out


class PrivilegedFeatures:
    """The privileged low-dimensional state (see the module docstring): ``features(obs, info) -> (25,)``.

    `without`: names of PRIVILEGED_LAYOUT parts left out (a control: e.g. ("peg_in_hole",) keeps
    everything but where the hole is). `hole_noise_mm`: the hole's position is known only to within a
    horizontal error drawn once per episode, N(0, hole_noise_mm^2) per axis, added to the peg_in_hole part
    (as a perception error would be: constant over the episode); :meth:`new_episode` draws it from the
    episode's generator. It measures how large an error in where the hole is the policy can make up for by
    touch - the tolerance a representation's probe error must meet.
    """

    kind = "privileged"

    def __init__(self, without=(), hole_noise_mm: float = 0.0):
        self.hole_noise_mm = float(hole_noise_mm)
        if not (math.isfinite(self.hole_noise_mm) and self.hole_noise_mm >= 0):
            raise ValueError(f"hole_noise_mm must be >= 0, got {hole_noise_mm!r}")
        self.hole_error = np.zeros(3)
        names = [n for n, _, _ in PRIVILEGED_LAYOUT]
        without = tuple(without)
        unknown = [w for w in without if w not in names]
        if unknown:
            raise ValueError(f"privileged_without: unknown part {', '.join(map(repr, unknown))}; the parts are "
                             f"{', '.join(names)}")
        self.without = without
        self.layout = tuple(row for row in PRIVILEGED_LAYOUT if row[0] not in without)
        if not self.layout:
            raise ValueError("privileged_without leaves no part of the privileged state")
        self.dim = sum(n for _, n, _ in self.layout)
        self.space = gym.spaces.Box(-np.inf, np.inf, (self.dim,), np.float32)
        self.modalities = ("proprio", "ft")

    def check(self, space: gym.spaces.Space, where: str = "the env") -> None:
        if not isinstance(space, gym.spaces.Dict) or not all(k in space.spaces for k in ("proprio", "ft")):
            raise EncoderMismatchError(f"the privileged state needs the cell's proprio and ft observations; {where} "
                                       f"has {list(getattr(space, 'spaces', {})) or type(space).__name__}")

    def new_episode(self, rng: np.random.Generator) -> None:
        """Draw this episode's error in the hole's position (nothing drawn without hole noise)."""
        self.hole_error = np.zeros(3)
        if self.hole_noise_mm > 0:
            self.hole_error[:2] = rng.normal(0.0, self.hole_noise_mm / 1000.0, 2)

    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        if info is None or "peg_pos_in_hole" not in info:
            raise ValueError("the privileged state needs the cell's info (peg_pos_in_hole, goal_pos)")
        p = np.asarray(obs["proprio"], np.float64)
        tip = p[:3]
        parts = {
            "peg_in_hole": np.asarray(info["peg_pos_in_hole"], np.float64) + self.hole_error,
            "goal_minus_tip": np.asarray(info["goal_pos"], np.float64) - tip,
            "tip_velocity": p[3:6],
            "tip_quaternion": p[6:10],
            "tip_angular_velocity": p[10:13],
            "tip_position": tip,
            "force_torque_mean": np.asarray(obs["ft"], np.float64).mean(axis=0),
        }
        return np.concatenate([parts[name] * scale for name, _, scale in self.layout]).astype(np.float32)

    def describe(self) -> dict[str, Any]:
        out = {"kind": "privileged", "dim": self.dim,
               "layout": [{"name": n, "size": k, "scale": s} for n, k, s in self.layout]}
        if self.without:
            out["without"] = list(self.without)
        if self.hole_noise_mm:
            out["hole_noise_mm"] = self.hole_noise_mm
        return out


class EncodedObservation(gym.ObservationWrapper):
    """The cell with its observation replaced by z = FrozenEncoder(observation): ``Box(z_dim)`` float32.

    `encoder`: a FrozenEncoder, a representation checkpoint directory or an :class:`EncoderFeatures`.
    Raises EncoderMismatchError at construction when the env lacks a modality of the encoder or renders
    images of another size. `slot`: this env's memory in features with hole_memory (wrappers that share one
    EncoderFeatures need distinct slots).
    """

    def __init__(self, env: gym.Env, encoder, device: str = "cpu", slot: int = 0):
        super().__init__(env)
        self.slot = int(slot)
        self.features = encoder if isinstance(encoder, EncoderFeatures) else EncoderFeatures(encoder, device)
        self.features.check(env.observation_space)
        self.observation_space = self.features.space

    @property
    def encoder(self):
        return self.features.encoder

    def reset(self, *, seed=None, options=None):
        self.features.reset_memory(self.slot)  # with hole_memory: a new episode in this env's memory
        return super().reset(seed=seed, options=options)

    def observation(self, observation):
        return self.features.batch([observation], [self.slot])[0]


class PrivilegedState(gym.Wrapper):
    """The cell with its observation replaced by the privileged state (``Box(25)``; module docstring)."""

    def __init__(self, env: gym.Env, features: PrivilegedFeatures | None = None):
        super().__init__(env)
        self.features = features or PrivilegedFeatures()
        self.features.check(env.observation_space)
        self.observation_space = self.features.space

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        if self.features.hole_noise_mm:
            # the episode's own generator (from its reset seed), so training episodes are reproducible
            self.features.new_episode(np.random.default_rng([int(seed or 0), 7]))
        return self.features(obs, info), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self.features(obs, info), reward, terminated, truncated, info


class FeatureSpec(NamedTuple):
    """What a subprocess worker needs to build the policy's EncoderFeatures itself (picklable): the encoder's
    checkpoint directory and the feature options (EncoderFeatures' arguments of the same names)."""

    encoder: str
    proprio: bool = False
    hole_estimate: bool = False
    hole_memory: bool = False
    z: bool = True
    ft: bool = False
    z_components: int = 0
    contact_steps: bool = False
    contact_form: str = "seconds"


def make_features(encoder, device: str = "cpu", proprio: bool = False, hole_estimate: bool = False,
                  hole_memory: bool = False, z: bool = True, ft: bool = False, z_components: int = 0,
                  contact_steps: bool = False, contact_form: str = "seconds"):
    """EncoderFeatures for a checkpoint directory / FrozenEncoder (with the raw proprioception beside z when
    `proprio`, the encoder's hole estimate when `hole_estimate`, remembered over the episode when
    `hole_memory`), PrivilegedFeatures for None / "none"; an existing feature map (including
    vtrl.end_to_end.RawFeatures) as it is. A :class:`FeatureSpec` (or a plain tuple in its order) names them
    together (subprocess workers)."""
    from .end_to_end import RawFeatures

    if encoder is None or (isinstance(encoder, str) and encoder == "none"):
        return PrivilegedFeatures()
    if isinstance(encoder, (EncoderFeatures, PrivilegedFeatures, RawFeatures)):
        return encoder
    if isinstance(encoder, tuple):
        spec = FeatureSpec(*encoder)
        encoder, proprio, hole_estimate, hole_memory, z, ft, z_components, contact_steps, contact_form = spec
    return EncoderFeatures(encoder, device, proprio=bool(proprio), hole_estimate=bool(hole_estimate),
                           hole_memory=bool(hole_memory), z=bool(z), ft=bool(ft), z_components=int(z_components),
                           contact_steps=bool(contact_steps), contact_form=contact_form)


def wrap_features(env: gym.Env, features) -> gym.Env:
    """`env` wrapped so that its observation is `features` (EncodedObservation or PrivilegedState)."""
    from .end_to_end import RawFeatures, RawObservation

    if isinstance(features, PrivilegedFeatures):
        return PrivilegedState(env, features)
    if isinstance(features, RawFeatures):
        return RawObservation(env, features)
    return EncodedObservation(env, features)
