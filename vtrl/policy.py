"""TRPO policies on a frozen representation (or on the privileged state): training, checkpoints, loading.

``train_policy(encoder, out_dir, PolicyConfig(...))`` trains an sb3-contrib TRPO ``MlpPolicy`` (Tanh MLP,
``net_arch`` pi = vf = [128, 128]) in ``vt/PegInsertion-v0``. The policy sees z = FrozenEncoder(obs)
(:class:`vtrl.encoded_env.EncodedObservation`, the encoder runs once per step under no_grad, outside
the policy: TRPO differentiates every policy parameter, a frozen features extractor crashes it), or
with ``encoder=None`` the privileged 25-d state (:class:`vtrl.encoded_env.PrivilegedState`, the upper
bound baseline). Actions are in [-1, 1]^3, rescaled to +-max_displacement metres (gymnasium
RescaleAction); rewards are multiplied by ``reward_scale`` for learning only (reported returns and
reward % are the cell's own).

Budget and order: training runs whole TRPO updates (``steps_per_update`` env steps each, split over
``envs`` environments; episodes continue across updates) until at least ``episodes`` training episodes
have finished. Episode k of environment j is reset with the seed ``episode_seeds(seed, k * envs + j)``.
Every ``eval_every`` training episodes (and at the end) the policy is evaluated on ``eval_episodes``
fixed episodes (seed ``eval_seed``, the same episodes each time) with deterministic actions (the mean)
and with stochastic ones (drawn from each episode's own generator, so evaluation never moves the
training RNG); both go to ``eval.jsonl``.

Output directory (after every update, committed in one atomic step: the files are written into a fresh folder
and fsynced, then one rename switches ``out_dir/.checkpoint/current`` to it, and each name below is a link
through that pointer, so a kill at any moment leaves the previous checkpoint or the new one, whole
(``vtdata.files.commit_checkpoint``); ``checkpoint.json``'s ``files`` lists the sha256 of every binary file,
checked on resume and load):

* ``model.safetensors``  - the policy network (actor, critic, log std): portable weights;
* ``trpo.zip``           - the sb3 model (policy, critic optimizer, hyper-parameters, counters);
* ``train_state.pt``     - RNG states (torch, numpy, python) and the per-env episode counters;
* ``encoder/``           - a copy of the frozen encoder (checkpoint.json, model.safetensors), so that
  the directory is self-contained for ``vt push`` / ``vt pull`` and ``vt eval --policy DIR``;
* ``episodes.jsonl``     - one line per finished training episode (outcome, steps, return, reward %);
* ``eval.jsonl``         - one line per periodic evaluation (deterministic and stochastic summaries);
* ``training_curve.png`` - reward % of the maximum and outcome shares against training episodes;
* ``checkpoint.json``    - ``"kind": "policy"``, PolicyConfig, the encoder's identity (source path, sha256
  of its checkpoint.json and weights, its dataset's immutable id and reference, model config), peg,
  image size, seed, code version (and ``earlier_code_versions``: those of the sessions before a resume),
  progress counters (updates, episodes, timesteps, and the wall ``seconds`` and ``sessions`` summed over
  resumes), latest metrics, ``files``;
* ``README.md``          - the model card (vtrl.policy_card).

``resume=True`` continues from the last completed update: policy, critic optimizer, RNG states,
counters and logs are restored; the episodes that were running when the run stopped are dropped and the
environments start the next episodes of their seed sequence. So a resumed run is a valid continuation
but not bit-identical to an uninterrupted one. Config fields other than ``episodes``, ``threads``,
``eval_every`` and ``eval_episodes`` must match the checkpoint's, and the encoder's weights must be the
same.

``encoder="end-to-end"``: the paper's end-to-end baseline (vtrl.end_to_end): the policy sees the raw
observation and an encoder of the representation's architecture, randomly initialized, is part of the
policy (``MultiInputPolicy`` with a features extractor) and is trained by TRPO with it.

Threads: ``threads`` (default 1) torch threads in the trainer; with the sb3 reference's measurement
(and the same seed) runs are bit-identical for a given thread count.
"""

from __future__ import annotations

import vtdata  # noqa: F401  (MUJOCO_GL before mujoco; registers the env) - keep first

import dataclasses
import copy
import functools
import io
import json
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import numpy as np

from vtdata.cell.reward import OUTCOME_LABELS, reward_percent
from vtdata.files import atomic_write as _atomic_write
from vtdata.files import commit_checkpoint, lock_output, new_checkpoint_stage
from vtdata.files import json_default
from vtdata.files import rng_state as _rng_state
from vtdata.files import set_rng_state as _set_rng_state
from vtdata.files import sha256 as _sha256

from .encoded_env import (NORMALIZATION_FILE, VEC_ENVS, EncoderFeatures, FeatureSpec, PrivilegedFeatures,
                          check_contact_form, make_features, read_normalization, wrap_features)

FORMAT_VERSION = 1
KIND = "policy"
CHECKPOINT_FILE = "checkpoint.json"
WEIGHTS_FILE = "model.safetensors"
SB3_FILE = "trpo.zip"
STATE_FILE = "train_state.pt"
ENCODER_DIR = "encoder"
EPISODES_FILE = "episodes.jsonl"
EVAL_LOG_FILE = "eval.jsonl"
CURVE_FILE = "training_curve.png"
CARD_FILE = "README.md"
ENCODER_FILES = ("checkpoint.json", "model.safetensors")
CHECKPOINT_NAMES = (WEIGHTS_FILE, SB3_FILE, STATE_FILE, EPISODES_FILE, EVAL_LOG_FILE, CURVE_FILE, CHECKPOINT_FILE,
                    CARD_FILE)  # encoder/ is written once, before the first checkpoint
LOCK_FILE = ".vt-lock"  # held by the process that trains into the folder
# Fields that may differ on resume: how long, how often evaluated, how fast - not what is computed.
RESUMABLE_FIELDS = ("episodes", "threads", "eval_every", "eval_episodes", "device", "vec_env")


class PolicyExistsError(FileExistsError, ValueError):
    """out_dir holds a policy checkpoint already and resume was not asked for."""


class PolicyMismatchError(ValueError):
    """A policy used with a cell it was not trained for (another peg, image size, encoder)."""


# ------------------------------------------------------------------------------------------------ config
def _whole(name: str, value, low: int) -> None:
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < low:
        raise ValueError(f"{name} must be a whole number >= {low}, got {value!r}")


def _number(name: str, value, low: float, high: float, strict_low: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value < low or value > high or (strict_low and value == low):
        raise ValueError(f"{name} must be a number in {'(' if strict_low else '['}{low:g}, {high:g}], got {value!r}")


@dataclass(frozen=True)
class PolicyConfig:
    """TRPO training configuration, validated on construction (ValueError naming the field).

    ``image_size`` must equal the encoder's (the cell renders at that size). ``steps_per_update``: env
    steps per TRPO update over all envs (sb3's n_steps is this / envs, rounded up). ``eval_every``: 0 means
    a tenth of ``episodes``. ``learning_rate`` is the critic's (Adam); the policy step is set by
    ``target_kl``. ``z_norm_steps``: env steps of uniformly random actions (seeded by ``seed``) whose z
    give the per-dimension mean and spread that standardize z for the policy (0: raw z); ignored for the
    privileged state.
    """

    peg: str = "square"
    episodes: int = 200
    seed: int = 0
    envs: int = 1
    max_steps: int = 500
    image_size: int = 128
    clearance_mm: float = 2.0
    steps_per_update: int = 2048
    net_arch: tuple[int, ...] = (128, 128)
    batch_size: int = 128
    gamma: float = 0.99
    gae_lambda: float = 0.95
    target_kl: float = 0.01
    learning_rate: float = 1e-3
    n_critic_updates: int = 10
    cg_max_steps: int = 15
    log_std_init: float = -0.5
    reward_scale: float = 0.1
    completion_credit: bool = True  # pay, on completing, the discounted reward of staying at the bottom
    shaping: float = 0.0  # potential-based shaping: -shaping x the tip's distance (m) to the hole's bottom
    z_norm_steps: int = 1000
    privileged_without: tuple[str, ...] = ()  # --encoder none: parts of the privileged state left out
    hole_noise_mm: float = 0.0  # --encoder none: per-episode error in the hole's position (std per axis, mm)
    box_range_mm: float | None = None  # box placements within +-this of the cell's range centre (None: the cell's)
    with_proprio: bool = False  # a frozen encoder: the policy sees z and the raw proprioception
    with_hole_estimate: bool = False  # a frozen encoder with a hole head: the policy also sees its hole estimate
    hole_memory: bool = False  # with_hole_estimate: that estimate remembered over the episode (HoleMemory)
    without_z: bool = False  # a frozen encoder: the policy sees only what goes beside z (proprio, hole estimate)
    with_ft: bool = False  # a frozen encoder: the policy also sees the F/T window's mean (6 numbers)
    z_components: int = 0  # a frozen encoder: the policy sees z's this many leading principal components (0: all z)
    contact_steps: bool = False  # a frozen encoder: the policy also sees how long it has pressed (ContactCounter)
    contact_form: str = "seconds"  # contact_steps' form: "seconds" or "bounded" (1 - exp(-seconds); CONTACT_FORMS)
    tactile: bool = False  # the cell has tactile pads (set automatically for an encoder that uses them)
    tactile_size: tuple[int, int] = (16, 16)
    eval_every: int = 0
    eval_episodes: int = 5
    eval_seed: int = 1_000_003
    threads: int = 1
    device: str = "cpu"
    vec_env: str = "subproc"  # envs > 1: "subproc" (one process per env), "dummy" (all in this one) or
    # "grouped" (one process per core, each encoding its envs in one batch: vtrl.vec_grouped)

    def __post_init__(self):
        from vtdata.cell.shapes import PEG_SHAPES

        if self.peg not in PEG_SHAPES:
            raise ValueError(f"unknown peg {self.peg!r}; choose one of: {', '.join(PEG_SHAPES)}")
        for name, low in (("episodes", 1), ("seed", 0), ("envs", 1), ("max_steps", 1), ("image_size", 16),
                          ("steps_per_update", 2), ("batch_size", 2), ("n_critic_updates", 1),
                          ("cg_max_steps", 1), ("z_norm_steps", 0), ("eval_every", 0), ("eval_episodes", 0),
                          ("eval_seed", 0), ("z_components", 0),
                          ("threads", 1)):
            _whole(name, getattr(self, name), low)
        object.__setattr__(self, "net_arch", tuple(int(n) for n in self.net_arch))
        object.__setattr__(self, "tactile_size", tuple(int(n) for n in self.tactile_size))
        object.__setattr__(self, "privileged_without", tuple(self.privileged_without))
        PrivilegedFeatures(self.privileged_without, self.hole_noise_mm)  # names and the noise checked here
        if self.box_range_mm is not None:
            _number("box_range_mm", self.box_range_mm, 0.0, 60.0)
        if not isinstance(self.tactile, bool):
            raise ValueError(f"tactile must be true or false, got {self.tactile!r}")
        if not isinstance(self.with_proprio, bool):
            raise ValueError(f"with_proprio must be true or false, got {self.with_proprio!r}")
        if not isinstance(self.with_hole_estimate, bool):
            raise ValueError(f"with_hole_estimate must be true or false, got {self.with_hole_estimate!r}")
        if not isinstance(self.hole_memory, bool):
            raise ValueError(f"hole_memory must be true or false, got {self.hole_memory!r}")
        if self.hole_memory and not self.with_hole_estimate:
            raise ValueError("hole_memory (--hole-memory) remembers the encoder's hole estimate over the episode: "
                             "it needs with_hole_estimate (--with-hole-estimate) too")
        if not isinstance(self.without_z, bool):
            raise ValueError(f"without_z must be true or false, got {self.without_z!r}")
        if not isinstance(self.with_ft, bool):
            raise ValueError(f"with_ft must be true or false, got {self.with_ft!r}")
        if not isinstance(self.contact_steps, bool):
            raise ValueError(f"contact_steps must be true or false, got {self.contact_steps!r}")
        check_contact_form(self.contact_form, self.contact_steps)
        if self.without_z and not (self.with_proprio or self.with_hole_estimate or self.with_ft):
            raise ValueError("without_z (--without-z) leaves z out and keeps what goes beside it: it needs "
                             "with_proprio (--with-proprio), with_ft (--with-ft) or with_hole_estimate "
                             "(--with-hole-estimate)")
        if self.z_components and self.without_z:
            raise ValueError("z_components (--z-components) projects z onto its leading principal components: it "
                             "cannot go with without_z (--without-z), which leaves z out")
        if self.z_components and self.z_components > self.z_norm_steps:
            raise ValueError(f"z_components (--z-components) {self.z_components} are fitted on the z_norm_steps "
                             f"(--z-norm-steps) frames of random actions, {self.z_norm_steps} here: use at least "
                             f"as many steps as components (the default, 1000), or no components")
        if not isinstance(self.completion_credit, bool):
            raise ValueError(f"completion_credit must be true or false, got {self.completion_credit!r}")
        if not self.net_arch or any(n < 1 for n in self.net_arch):
            raise ValueError(f"net_arch must be a non-empty list of layer widths >= 1, got {self.net_arch!r}")
        _number("gamma", self.gamma, 0.0, 1.0)
        _number("gae_lambda", self.gae_lambda, 0.0, 1.0)
        _number("target_kl", self.target_kl, 0.0, 10.0, strict_low=True)
        _number("learning_rate", self.learning_rate, 0.0, 1.0, strict_low=True)
        _number("log_std_init", self.log_std_init, -10.0, 2.0)
        _number("reward_scale", self.reward_scale, 0.0, 1e3, strict_low=True)
        _number("shaping", self.shaping, 0.0, 1e3)
        _number("clearance_mm", self.clearance_mm, 0.0, 20.0, strict_low=True)
        if not isinstance(self.device, str) or not self.device:
            raise ValueError(f"device must be a torch device name, got {self.device!r}")
        if self.vec_env not in VEC_ENVS:
            raise ValueError(f"vec_env must be one of {', '.join(VEC_ENVS)}, got {self.vec_env!r}")

    @property
    def n_steps(self) -> int:
        """sb3's rollout length per env."""
        return max(1, math.ceil(self.steps_per_update / self.envs))

    @property
    def eval_interval(self) -> int:
        return self.eval_every or max(1, self.episodes // 10)

    def sensor_options(self) -> dict[str, Any]:
        """The cell options that give the policy's sensors (tactile pads), for evaluation cells too."""
        return {"tactile": True, "tactile_size": tuple(self.tactile_size)} if self.tactile else {}

    def placement_options(self) -> dict[str, Any]:
        """The cell's box ranges for box_range_mm (none: the cell's default ranges)."""
        if self.box_range_mm is None:
            return {}
        from vtdata.cell.env import CellConfig

        d, r = CellConfig(), self.box_range_mm / 1000.0
        cx, cy = (sum(d.box_x_range) / 2, sum(d.box_y_range) / 2)
        return {"box_x_range": (cx - r, cx + r), "box_y_range": (cy - r, cy + r)}

    def cell_options(self) -> dict[str, Any]:
        return {"peg": self.peg, "image_size": self.image_size, "max_steps": self.max_steps,
                "clearance_mm": self.clearance_mm, **self.sensor_options(), **self.placement_options()}

    def feature_options(self) -> dict[str, Any]:
        """The encoder feature options, as EncoderFeatures / make_features / FeatureSpec name them."""
        return {"proprio": self.with_proprio, "hole_estimate": self.with_hole_estimate,
                "hole_memory": self.hole_memory, "z": not self.without_z, "ft": self.with_ft,
                "z_components": self.z_components, "contact_steps": self.contact_steps,
                "contact_form": self.contact_form}

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["net_arch"] = list(self.net_arch)
        if self.tactile:
            d["tactile_size"] = list(self.tactile_size)
        else:  # policies without pads keep the dict (and the pipeline fingerprint) they always had
            d.pop("tactile")
            d.pop("tactile_size")
        if self.privileged_without:
            d["privileged_without"] = list(self.privileged_without)
        else:
            d.pop("privileged_without")
        if not d["hole_noise_mm"]:  # vt's later options are absent when off (the old fingerprints stay)
            d.pop("hole_noise_mm")
        if d["box_range_mm"] is None:
            d.pop("box_range_mm")
        if not d["with_proprio"]:
            d.pop("with_proprio")
        if not d["with_hole_estimate"]:
            d.pop("with_hole_estimate")
        if not d["hole_memory"]:
            d.pop("hole_memory")
        if not d["without_z"]:
            d.pop("without_z")
        if not d["with_ft"]:
            d.pop("with_ft")
        if not d["z_components"]:
            d.pop("z_components")
        if not d["contact_steps"]:
            d.pop("contact_steps")
        if d["contact_form"] == "seconds":
            d.pop("contact_form")
        if not d["shaping"]:
            d.pop("shaping")
        if self.vec_env == "subproc":  # how envs run changes speed only; the default keeps the old dict
            d.pop("vec_env")
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "PolicyConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        d = {"completion_credit": False, **d}  # policies trained before the option had none
        return cls(**{k: (tuple(v) if k in ("net_arch", "tactile_size", "privileged_without") else v)
                      for k, v in d.items() if k in known})


def with_encoder_sensors(config: PolicyConfig, features) -> PolicyConfig:
    """`config` with the tactile pads an encoder that uses them was trained with (the cell must give them)."""
    if isinstance(features, EncoderFeatures) and "tactile" in features.modalities:
        size = (features.encoder.metadata or {}).get("tactile_size") or config.tactile_size
        return dataclasses.replace(config, tactile=True, tactile_size=tuple(int(n) for n in size))
    return config


def config_differences(stored: dict, current: dict) -> list[str]:
    return sorted(k for k in set(stored) | set(current)
                  if k not in RESUMABLE_FIELDS and json.loads(json.dumps(stored.get(k)))
                  != json.loads(json.dumps(current.get(k))))


# ------------------------------------------------------------------------------------------------ files




def _jsonl(rows: list[dict]) -> bytes:
    return "".join(json.dumps(r, default=json_default) + "\n" for r in rows).encode("utf-8")




def _read_jsonl(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    return [json.loads(x) for x in path.read_text(encoding="utf-8").splitlines() if x.strip()]


def read_policy_metadata(directory: str | os.PathLike) -> dict[str, Any]:
    """checkpoint.json of a policy directory; FileNotFoundError / PolicyMismatchError otherwise."""
    path = Path(directory) / CHECKPOINT_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: {directory} holds no policy (train one with `vt train-policy`)")
    meta = json.loads(path.read_text(encoding="utf-8"))
    if meta.get("kind") != KIND:
        if isinstance(meta.get("model_config"), dict):
            raise PolicyMismatchError(f"{directory} is a representation checkpoint (`vt train-repr`), not a policy; "
                                      f"train a policy on it with `vt train-policy --encoder {directory} ...`")
        raise PolicyMismatchError(f"{directory} is not a policy directory (checkpoint.json has kind "
                                  f"{meta.get('kind')!r}; policies come from `vt train-policy`)")
    return meta


def is_policy_dir(path: str | os.PathLike) -> bool:
    p = Path(path) / CHECKPOINT_FILE
    if not p.is_file():
        return False
    try:
        return json.loads(p.read_text(encoding="utf-8")).get("kind") == KIND
    except (OSError, ValueError):
        return False


def _verify(directory: Path, meta: dict) -> None:
    from vtdata.model_store import verify_model_files

    try:
        verify_model_files(directory, meta)
    except ValueError as exc:
        raise RuntimeError(f"policy checkpoint {directory} is damaged: {exc}") from None






# ------------------------------------------------------------------------------------------------ encoder
def is_end_to_end(encoder) -> bool:
    return isinstance(encoder, str) and encoder.strip().lower() == "end-to-end"


def resolve_encoder(encoder) -> tuple[Path | None, str | None]:
    """(checkpoint directory, store reference or None) of --encoder: a directory, NAME@VERSION of the local
    model store, or None / "none" (the privileged state) / "end-to-end" (no checkpoint either)."""
    if encoder is None or (isinstance(encoder, str) and encoder.strip().lower() in ("none", "end-to-end")):
        return None, None
    text = str(encoder)
    path = Path(text).expanduser()
    found: tuple[Path, str | None] | None = None
    if path.is_dir():
        found = path.resolve(), None
    elif "@" in text and not path.exists():
        from vtdata.model_store import ModelStore
        from vtdata.store import parse_ref

        ref = parse_ref(text)
        if ref.is_hub:
            raise ValueError(f"--encoder {text}: Hub models are not used directly; `vt pull {text} --kind model "
                             f"--to DIR` first and pass --encoder DIR")
        stored, _ = ModelStore().resolve(ref)
        found = Path(stored), str(ref)
    if found is not None:
        if is_policy_dir(found[0]):
            raise ValueError(f"--encoder {text} is a policy (`vt train-policy`), not a representation checkpoint "
                             f"(`vt train-repr --out DIR`)")
        if not (found[0] / "checkpoint.json").is_file():
            raise ValueError(f"--encoder {text}: {found[0]} holds no checkpoint.json; pass the output folder of "
                             f"`vt train-repr --out DIR`")
        return found
    raise ValueError(f"--encoder {text!r} is neither a representation checkpoint directory (`vt train-repr --out "
                     f"DIR`), a NAME@VERSION of the local model store, 'none' nor 'end-to-end'")


def encoder_identity(directory: Path, reference: str | None = None) -> dict[str, Any]:
    """What identifies an encoder: paths, sha256 of its checkpoint.json and weights, its dataset's id."""
    from vtdata.model_store import file_sha256

    meta = json.loads((directory / "checkpoint.json").read_text(encoding="utf-8"))
    weights = file_sha256(directory / "model.safetensors")
    recorded = (meta.get("files") or {}).get("model.safetensors")
    if recorded is not None and recorded != weights:
        raise RuntimeError(f"{directory}/model.safetensors does not match its checkpoint.json (sha256 {weights}, "
                           f"recorded {recorded}): the encoder checkpoint is damaged")
    model = meta.get("model_config") or {}
    dataset = meta.get("dataset") or {}
    return {
        "kind": "encoder",
        "source_path": str(directory),
        "reference": reference,
        "checkpoint_sha256": file_sha256(directory / "checkpoint.json"),
        "weights_sha256": weights,
        "epoch": meta.get("epoch"),
        "dataset_immutable_id": dataset.get("immutable_id"),
        "dataset_reference": dataset.get("reference"),
        "dataset_path": dataset.get("path"),
        "model_config": {k: model.get(k) for k in ("modalities", "fusion", "z_dim", "image_size", "touch_weight")
                         if k in model},
        "code_version": meta.get("code_version"),
        "copy": ENCODER_DIR,
    }


def z_statistics(features: EncoderFeatures, env, steps: int, seed: int) -> dict[str, Any]:
    """Per-dimension mean and spread of the raw features over `steps` steps of uniformly random actions in `env`
    (a bare cell), episodes reset with ``episode_seeds(seed + 7919, k)``; spreads are floored at 1e-3. With
    ``features.z_components``: z's leading principal components on the same frames (``"projection"``:
    :func:`principal_components`), and the mean and spread of the features with z projected."""
    from vtdata.seeding import episode_seeds

    from .encoded_env import principal_components, project

    rng = np.random.default_rng([int(seed), 7919])
    zs, episode, start = [], 0, True
    obs, _ = env.reset(seed=episode_seeds(seed + 7919, episode)[0])
    for _ in range(steps):
        zs.append(features.batch([obs], [STATS_SLOT], [start], raw=True)[0])
        start = False
        obs, _r, terminated, truncated, _info = env.step(rng.uniform(-1.0, 1.0, 3) * env.config.max_displacement)
        if terminated or truncated:
            episode += 1
            start = True
            obs, _ = env.reset(seed=episode_seeds(seed + 7919, episode)[0])
    z = np.asarray(zs, np.float64)
    projection = None
    if features.z_components:
        projection = principal_components(z[:, :features.z_dim], features.z_components)
        projected = project(z[:, :features.z_dim], projection["mean"], projection["std"], projection["vectors"])
        z = np.concatenate([projected, z[:, features.z_dim:]], axis=1)
    mean, std = z.mean(axis=0), np.maximum(z.std(axis=0), 1e-3)
    fixed = features.fixed_scale()
    mean[fixed], std[fixed] = 0.0, 1.0  # parts with their own scale (contact_steps: seconds pressed)
    out = {"mean": mean.astype(np.float32).tolist(),
           "std": std.astype(np.float32).tolist(),
           "steps": int(steps), "episodes": episode + 1, "seed": int(seed),
           "actions": "uniform in [-1, 1]^3 x max_displacement"}
    if projection is not None:
        out["projection"] = {k: np.asarray(v, np.float32).tolist() for k, v in projection.items()}
    return out


def _copy_encoder(src: Path, out: Path) -> None:
    """src's checkpoint.json + model.safetensors into out/encoder (temporary sibling + rename)."""
    target = out / ENCODER_DIR
    if target.exists():
        shutil.rmtree(target)
    tmp = Path(tempfile.mkdtemp(dir=out, prefix=".encoder-"))
    try:
        for name in ENCODER_FILES:
            shutil.copyfile(src / name, tmp / name)
        os.replace(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


# ------------------------------------------------------------------------------------------------ envs
class SeededEpisodes(gym.Wrapper):
    """Reset k of env `rank` (of `envs`) uses ``episode_seeds(seed, k * envs + rank)``, whatever seed
    the caller passes (so auto-resets in a VecEnv are reproducible and resumable)."""

    def __init__(self, env: gym.Env, seed: int, rank: int, envs: int, start: int = 0):
        super().__init__(env)
        self.base_seed, self.rank, self.envs = int(seed), int(rank), int(envs)
        self.episodes_started = int(start)

    def reset(self, *, seed=None, options=None):
        from vtdata.seeding import episode_seeds

        env_seed, _ = episode_seeds(self.base_seed, self.episodes_started * self.envs + self.rank)
        self.episodes_started += 1
        return self.env.reset(seed=env_seed, options=options)


class CompletionCredit(gym.Wrapper):
    """On the step that completes the insertion (and ends the episode), add the discounted reward the
    policy would have earned by staying at the bottom until the time limit:
    ``r_completion * sum_{k=1..R} gamma^k`` with R = max_steps - step.

    Without it the episode's end is a trap: completing pays r_completion once and stops the reward, while
    staying in the hole short of the bottom pays 4-6 on every remaining step, so the optimal policy under
    the cell's reward with termination never completes (the privileged policy stopped 22-25 mm deep in
    the 40 mm hole). With it the discounted training objective ranks outcomes as the reported reward %
    does (vtdata.cell.reward.reward_percent credits the same steps, undiscounted). Learning only: the
    cell's own reward and returns are unchanged."""

    def __init__(self, env: gym.Env, gamma: float):
        super().__init__(env)
        self.gamma = float(gamma)

    def credit(self, steps_left: int) -> float:
        r = self.env.unwrapped.config.reward.r_completion
        g = self.gamma
        if steps_left <= 0:
            return 0.0
        return r * (g * steps_left if g == 1.0 else g * (1.0 - g ** steps_left) / (1.0 - g))

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated and info.get("completed"):
            reward = float(reward) + self.credit(self.env.unwrapped.config.max_steps - int(info["step"]))
        return obs, reward, terminated, truncated, info


class PotentialShaping(gym.Wrapper):
    """Potential-based reward shaping (Ng et al. 1999), learning only: Phi(s) = -k ||s - (0, 0, -h_d)||, the
    tip's distance (m) to the hole's bottom times k, and each step adds gamma Phi(s') - Phi(s) (Phi = 0 at a
    terminal state, so the optimal policy is the cell reward's). It gives a gradient where the staged reward
    has none: from hovering aligned above the hole down to its mouth (alignment pays 2 - c_a |s_xy| at any
    height), and across the box top towards the hole."""

    def __init__(self, env: gym.Env, k: float, gamma: float):
        super().__init__(env)
        self.k, self.gamma = float(k), float(gamma)
        self._phi = 0.0

    def potential(self, info: dict) -> float:
        depth = self.env.unwrapped.config.hole_depth
        s = np.asarray(info["peg_pos_in_hole"], np.float64)
        return -self.k * float(np.linalg.norm(s - np.array([0.0, 0.0, -depth])))

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._phi = self.potential(info)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        phi = 0.0 if terminated else self.potential(info)
        reward = float(reward) + self.gamma * phi - self._phi
        self._phi = phi
        return obs, reward, terminated, truncated, info


class ScaleReward(gym.RewardWrapper):
    def __init__(self, env: gym.Env, scale: float):
        super().__init__(env)
        self.scale = float(scale)

    def reward(self, reward):
        return float(reward) * self.scale


def make_cell(options: dict[str, Any]):
    from vtdata.cell.env import PegInsertionEnv

    return PegInsertionEnv(**options)


RAW_CELL = "raw"  # make_training_env's features for a cell whose observation the VecEnv encodes


def make_training_env(options: dict[str, Any], features, seed: int, rank: int, envs: int, start: int = 0,
                      reward_scale: float = 1.0, threads: int | None = None,
                      completion_gamma: float | None = None, shaping: tuple[float, float] | None = None) -> gym.Env:
    """One training env: cell -> seeded resets -> features (z or privileged state) -> actions in [-1, 1]
    -> completion credit (`completion_gamma`, see CompletionCredit; None: none) -> potential shaping
    (`shaping`: (k, gamma), see PotentialShaping; None: none) -> scaled reward.
    `features`: an EncoderFeatures / PrivilegedFeatures, an encoder directory / None (built here: for
    subprocess workers), or RAW_CELL (the cell's own dict observation: an EncodedDummyVecEnv encodes it)."""
    if threads is not None:
        import torch

        torch.set_num_threads(threads)
    env = make_cell(options)
    env = SeededEpisodes(env, seed, rank, envs, start)
    if isinstance(features, PrivilegedFeatures):  # its own: envs in one process would share one per-episode noise
        features = copy.deepcopy(features)
    if not (isinstance(features, str) and features == RAW_CELL):
        env = wrap_features(env, make_features(features))
    shape = env.action_space.shape
    env = gym.wrappers.RescaleAction(env, np.full(shape, -1.0, np.float32), np.full(shape, 1.0, np.float32))
    if completion_gamma is not None:
        env = CompletionCredit(env, completion_gamma)
    if shaping is not None:
        env = PotentialShaping(env, *shaping)
    if reward_scale != 1.0:
        env = ScaleReward(env, reward_scale)
    return env


def make_vec_env(options: dict[str, Any], features, config: PolicyConfig, starts: list[int],
                 encoder_dir: Path | None):
    """The training VecEnv of ``config.envs`` cells.

    * one env, or vec_env "dummy": the envs in this process, one after another; a frozen encoder
      (EncoderFeatures) encodes the first half's observations on a second thread while the second half
      simulates (:class:`vtrl.vec_encoded.EncodedDummyVecEnv`; with one env: the per-env z bit for bit);
    * vec_env "subproc" (default for envs > 1): a SubprocVecEnv of spawned workers, one torch thread each,
      each encoding its own observations with its own copy of the encoder from `encoder_dir`;
    * vec_env "grouped": one spawned worker per core (at most one per env), each stepping its share of the
      cells and encoding their observations as one batch with its copy of the encoder
      (:class:`vtrl.vec_grouped.GroupedSubprocVecEnv`); training acts each rollout in the workers with a copy
      of the policy (:func:`vtrl.vec_grouped.worker_acting`).

    The privileged state and the end-to-end baseline's raw observation are made inside each env."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from .end_to_end import RawFeatures

    credit = config.gamma if config.completion_credit else None
    shaping = (config.shaping, config.gamma) if config.shaping else None
    if config.envs == 1 or config.vec_env == "dummy":
        encoded = isinstance(features, EncoderFeatures)
        fns = [functools.partial(make_training_env, options, RAW_CELL if encoded else features, config.seed, j,
                                 config.envs, starts[j], config.reward_scale, None, credit, shaping)
               for j in range(config.envs)]
        if encoded:
            from .vec_encoded import EncodedDummyVecEnv

            return EncodedDummyVecEnv(fns, features)
        return DummyVecEnv(fns)
    spec = None
    if isinstance(features, (RawFeatures, PrivilegedFeatures)):
        spec = features
    elif encoder_dir is not None:
        spec = FeatureSpec(str(encoder_dir), **config.feature_options())
    if config.vec_env == "grouped":
        from .vec_grouped import GroupedSubprocVecEnv, usable_cores

        encoded = isinstance(features, EncoderFeatures)
        fns = [functools.partial(make_training_env, options, RAW_CELL if encoded else spec, config.seed, j,
                                 config.envs, starts[j], config.reward_scale, None, credit, shaping)
               for j in range(config.envs)]
        return GroupedSubprocVecEnv(fns, workers=min(config.envs, usable_cores()),
                                    spec=spec if encoded else None, threads=1,
                                    observation_space=features.space if encoded else None)
    fns = [functools.partial(make_training_env, options, spec, config.seed, j, config.envs, starts[j],
                             config.reward_scale, 1, credit, shaping) for j in range(config.envs)]
    from vtdata.files import call_dying_with_parent  # a worker ends with the trainer (kill -9 included)

    return SubprocVecEnv([functools.partial(call_dying_with_parent, os.getpid(), fn) for fn in fns],
                         start_method="spawn")


# ------------------------------------------------------------------------------------------------ acting
RUNNER_SLOT = -1  # the HoleMemory slot of a PolicyRunner (training envs use 0, 1, ...)
STATS_SLOT = -2  # z_statistics'


class PolicyRunner:
    """A trained policy with the interface of the scripted ones (vtdata.policies): ``reset(rng, info)``,
    ``act(obs, info) -> displacement in m``. Deterministic: the Gaussian's mean; else a draw from the
    episode's generator (never the global torch RNG)."""

    def __init__(self, policy, features, max_displacement: float, deterministic: bool = True):
        self.policy = policy
        self.features = features
        self.max_displacement = float(max_displacement)
        self.deterministic = deterministic
        self._rng = np.random.default_rng(0)

    def reset(self, rng: np.random.Generator, info: dict) -> None:
        self._rng = rng
        if getattr(self.features, "hole_noise_mm", 0):
            self.features.new_episode(rng)
        if getattr(self.features, "stateful", False):  # its own slot: training envs may share the features
            self.features.reset_memory(RUNNER_SLOT)

    def action(self, x: np.ndarray) -> np.ndarray:
        """The policy's action in [-1, 1]^3 for the feature vector x."""
        import torch

        with torch.no_grad():
            if isinstance(x, dict):  # the end-to-end policy's raw observation
                obs = {k: torch.as_tensor(np.asarray(v, np.float32)[None], device=self.policy.device)
                       for k, v in x.items()}
            else:
                obs = torch.as_tensor(np.asarray(x, np.float32)[None], device=self.policy.device)
            dist = self.policy.get_distribution(obs).distribution
            mean = dist.mean[0].cpu().numpy().astype(np.float64)
            if self.deterministic:
                a = mean
            else:
                a = mean + dist.stddev[0].cpu().numpy() * self._rng.standard_normal(mean.shape)
        return np.clip(a, -1.0, 1.0)

    def act(self, obs: dict, info: dict) -> np.ndarray:
        if getattr(self.features, "stateful", False):
            return self.action(self.features.batch([obs], [RUNNER_SLOT])[0]) * self.max_displacement
        return self.action(self.features(obs, info)) * self.max_displacement


@dataclass
class LoadedPolicy:
    directory: Path
    meta: dict[str, Any]
    config: PolicyConfig
    policy: Any  # sb3 ActorCriticPolicy
    features: Any  # EncoderFeatures | PrivilegedFeatures

    def check_cell(self, cell_config, space=None, cross_peg: bool = False) -> None:
        """PolicyMismatchError unless the cell is the one the policy was trained for."""
        c = self.config
        if cell_config.peg != c.peg and not cross_peg:
            raise PolicyMismatchError(f"policy {self.directory} was trained on the {c.peg!r} peg, the cell has "
                                      f"{cell_config.peg!r}: evaluate with --peg {c.peg} (or pass --cross-peg to "
                                      f"test it on other pegs on purpose)")
        if cell_config.image_size != c.image_size:
            raise PolicyMismatchError(f"policy {self.directory} was trained with {c.image_size} px images, the "
                                      f"cell renders {cell_config.image_size} px: use --image-size {c.image_size}")
        if space is not None:
            self.features.check(space, "the cell")

    def runner(self, env, deterministic: bool = True, cross_peg: bool = False) -> PolicyRunner:
        self.check_cell(env.config, env.observation_space, cross_peg)
        return PolicyRunner(self.policy, self.features, env.config.max_displacement, deterministic)


def load_policy(directory: str | os.PathLike, device: str = "cpu") -> LoadedPolicy:
    """A trained policy directory: files checked against checkpoint.json, the sb3 policy (eval mode) and
    its features (the copied encoder, or the privileged state)."""
    from stable_baselines3.common.utils import get_device

    directory = Path(directory).expanduser()
    if not directory.is_dir():
        raise FileNotFoundError(f"policy directory {directory} does not exist")
    meta = read_policy_metadata(directory)
    _verify(directory, meta)
    config = PolicyConfig.from_dict(meta["policy_config"])
    if meta["encoder"]["kind"] == "end-to-end":
        from .end_to_end import EndToEndTRPO as algorithm
    else:
        from sb3_contrib import TRPO as algorithm
    model = algorithm.load(directory / SB3_FILE, device=get_device(device))
    policy = model.policy
    policy.set_training_mode(False)
    if meta["encoder"]["kind"] == "encoder":
        features = EncoderFeatures(directory / ENCODER_DIR, device, **config.feature_options())
        copied = meta["files"].get(f"{ENCODER_DIR}/model.safetensors")
        if copied != meta["encoder"]["weights_sha256"]:
            raise RuntimeError(f"{directory}: the copied encoder's weights ({copied}) are not the ones the policy "
                               f"was trained with ({meta['encoder']['weights_sha256']})")
        if features.config.image_size != config.image_size or features.dim != policy.observation_space.shape[0]:
            raise RuntimeError(f"{directory}: the copied encoder does not fit the policy (z {features.dim}, "
                               f"{features.config.image_size} px) - the checkpoint is inconsistent")
    elif meta["encoder"]["kind"] == "end-to-end":
        from .end_to_end import RawFeatures

        features = RawFeatures(config.image_size)
    else:
        features = PrivilegedFeatures(config.privileged_without, config.hole_noise_mm)
    return LoadedPolicy(directory, meta, config, policy, features)


_loaded: dict[str, LoadedPolicy] = {}


def make_policy_runner(directory: str, env, cross_peg: bool = False, deterministic: bool = True) -> PolicyRunner:
    """make_policy(env) for vtrl.evaluation.rollouts (picklable with functools.partial); the loaded policy
    is cached per process."""
    key = str(Path(directory).expanduser().resolve())
    if key not in _loaded:
        import torch

        torch.set_num_threads(1)
        _loaded[key] = load_policy(key)
    return _loaded[key].runner(env, deterministic, cross_peg)


# ------------------------------------------------------------------------------------------------ training
def _episode_record(info: dict, max_steps: int, reward_params, index: int, env_index: int,
                    timesteps: int) -> dict[str, Any]:
    steps = int(info["step"])
    ret = float(info["episode_return"])
    return {"episode": index, "env": env_index, "outcome": info["outcome"], "steps": steps,
            "episode_return": ret,
            "reward_percent": reward_percent(ret, steps, max_steps, bool(info["completed"]), reward_params),
            "sim_fault": info.get("sim_fault", ""), "timesteps": timesteps}


def evaluate_now(policy, features, env, episodes: int, seed: int, deterministic: bool) -> dict[str, Any]:
    """summarize() of `episodes` episodes (seed, 0..episodes-1) of the policy in `env` (a bare cell)."""
    from .evaluation import run_episode, summarize

    runner = PolicyRunner(policy, features, env.config.max_displacement, deterministic)
    return summarize(run_episode(env, runner, seed, i) for i in range(episodes))


def _plot_curve(episodes: list[dict], evals: list[dict], path: Path, title: str) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 3.6))
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    if episodes:
        x = np.arange(1, len(episodes) + 1)
        window = max(1, min(50, len(episodes) // 10 or 1))
        kernel = np.ones(window) / window

        def smooth(v):
            v = np.asarray(v, float)
            if window == 1:
                return v
            s = np.convolve(v, kernel, mode="full")[: len(v)]
            s[: window - 1] = np.cumsum(v[: window - 1]) / np.arange(1, window)
            return s

        ax1.plot(x, [e["reward_percent"] for e in episodes], ".", alpha=0.25, color="tab:blue", ms=3)
        ax1.plot(x, smooth([e["reward_percent"] for e in episodes]), color="tab:blue",
                 label=f"training (mean of {window})")
        shares = np.array([smooth([e["outcome"] == k for e in episodes]) for k in OUTCOME_LABELS])
        palette = {"completed": "tab:green", "inserted": "tab:olive", "touched": "tab:orange", "failed": "tab:red"}
        ax2.stackplot(x, shares, labels=list(OUTCOME_LABELS), alpha=0.8,
                      colors=[palette.get(k, "tab:gray") for k in OUTCOME_LABELS])
    if evals:
        ex = [e["episodes"] for e in evals]
        ax1.plot(ex, [e["deterministic"]["reward_percent_mean"] for e in evals], "o-", color="black",
                 label="eval, deterministic")
        if all("stochastic" in e for e in evals):
            ax1.plot(ex, [e["stochastic"]["reward_percent_mean"] for e in evals], "s--", color="gray",
                     label="eval, stochastic")
        ax2.plot(ex, [e["deterministic"]["completion_rate"] for e in evals], "o-", color="black",
                 label="eval completion (det.)")
    ax1.set_xlabel("training episodes")
    ax1.set_ylabel("reward, % of max")
    ax1.set_ylim(0, 100)
    ax1.legend(fontsize=8)
    ax1.set_title(title, fontsize=9)
    ax2.set_xlabel("training episodes")
    ax2.set_ylabel("share of episodes")
    ax2.set_ylim(0, 1)
    ax2.legend(fontsize=7, loc="upper left")
    ax2.set_title("outcomes (training episodes)", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    _atomic_write(path, buf.getvalue())


def train_policy(encoder, out_dir: str | os.PathLike, config: PolicyConfig, *, resume: bool = False,
                 progress: bool = True, on_update: Callable[[dict, Any], None] | None = None) -> dict[str, Any]:
    """Train (or continue, with resume) a TRPO policy; return a summary dict (see the module docstring).

    `on_update(row, model)`, if given, is called after every update has been saved, with that update's
    metrics and the sb3 TRPO model.

    `encoder`: a representation checkpoint directory, a NAME@VERSION of the local model store, or None /
    "none" for the privileged state. Bad input (an unknown field value, an image size other than the
    encoder's, an encoder whose modalities the cell lacks, an existing checkpoint without resume, a resume
    with other settings) raises ValueError before any training starts.
    """
    import torch
    from sb3_contrib import TRPO
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    from vtdata.cell.reward import RewardParams
    from vtdata.provenance import code_version

    if not isinstance(config, PolicyConfig):
        raise ValueError(f"config must be a PolicyConfig, got {type(config).__name__}")
    out = Path(out_dir).expanduser()
    has_checkpoint = (out / CHECKPOINT_FILE).exists()
    if has_checkpoint and not resume:
        raise PolicyExistsError(f"{out} already holds a policy checkpoint; pass --resume to continue it or choose "
                                f"another output directory")
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a directory")
    lock = lock_output(out / LOCK_FILE, str(out)) if out.is_dir() else None  # noqa: F841  (before it is read)
    enc_dir, enc_ref = resolve_encoder(encoder)
    stored = read_policy_metadata(out) if has_checkpoint else None
    torch.set_num_threads(config.threads)
    if config.privileged_without and (enc_dir is not None or is_end_to_end(encoder)):
        raise ValueError("privileged_without applies to --encoder none (the privileged state) only")
    if config.hole_noise_mm and (enc_dir is not None or is_end_to_end(encoder)):
        raise ValueError("hole_noise_mm applies to --encoder none (the privileged state) only")
    if config.with_ft and enc_dir is None:
        raise ValueError("with_ft (--with-ft) applies to a frozen encoder: the privileged state has the F/T mean "
                         "already and the end-to-end baseline sees the F/T window")
    if config.contact_steps and enc_dir is None:
        raise ValueError("contact_steps (--contact-steps) applies to a frozen encoder: the privileged state and the "
                         "end-to-end baseline have no such part")
    if config.z_components and enc_dir is None:
        raise ValueError("z_components (--z-components) applies to a frozen encoder: the privileged state and the "
                         "end-to-end baseline have no z")
    if config.without_z and enc_dir is None:
        raise ValueError("without_z (--without-z) applies to a frozen encoder: the privileged state and the "
                         "end-to-end baseline have no z")
    if config.with_proprio and enc_dir is None:
        raise ValueError("with_proprio (--with-proprio) applies to a frozen encoder: the privileged state and the "
                         "end-to-end baseline see the proprioception already")
    if config.with_hole_estimate and enc_dir is None:
        raise ValueError("with_hole_estimate (--with-hole-estimate) applies to a frozen encoder with a hole head "
                         "(vt train-repr --hole-weight W)")
    if is_end_to_end(encoder):
        from .end_to_end import RawFeatures

        features = RawFeatures(config.image_size)
        identity = features.describe()
    elif enc_dir is None:
        features = PrivilegedFeatures(config.privileged_without, config.hole_noise_mm)
        identity = features.describe()
    else:
        identity = encoder_identity(enc_dir, enc_ref)
        features = make_features(enc_dir, **config.feature_options())
    config = with_encoder_sensors(config, features)
    if stored is not None:
        diffs = config_differences(stored["policy_config"], config.to_dict())
        if stored["encoder"]["kind"] != identity["kind"]:
            diffs.append(f"encoder ({stored['encoder']['kind']} in the checkpoint, {identity['kind']} now)")
        elif identity["kind"] == "encoder" and stored["encoder"]["weights_sha256"] != identity["weights_sha256"]:
            diffs.append("encoder weights (sha256)")
        if diffs:
            raise ValueError(f"cannot resume {out}: {', '.join(diffs)} differ(s) from the checkpoint's; use the same "
                             f"settings and encoder, or a new output directory")
        _verify(out, stored)
        identity = stored["encoder"]

    if isinstance(features, EncoderFeatures) and features.config.image_size != config.image_size:
        raise ValueError(f"--image-size {config.image_size} differs from the encoder's {features.config.image_size} "
                         f"px (the policy would see images the encoder was not trained on): use --image-size "
                         f"{features.config.image_size} or leave it out")
    options = config.cell_options()
    if isinstance(features, PrivilegedFeatures):
        options["camera"] = False  # the privileged state uses no image: rendering is most of a step's cost
    eval_env = make_cell(options)
    try:
        features.check(eval_env.observation_space, "the cell")
        return _train(out, config, options, features, enc_dir, identity, stored, eval_env, progress, on_update,
                      TRPO, BaseCallback, tqdm, RewardParams(), code_version())
    finally:
        eval_env.close()


def _train(out, config, options, features, enc_dir, identity, stored, eval_env, progress, on_update, TRPO,
           BaseCallback, tqdm, reward_params, code) -> dict[str, Any]:
    import torch
    from safetensors.torch import save as save_tensors

    out.mkdir(parents=True, exist_ok=True)
    lock = lock_output(out / LOCK_FILE, str(out))  # noqa: F841  (one writer; held until training returns)
    if enc_dir is not None and stored is None:
        _copy_encoder(enc_dir, out)
        if config.z_norm_steps:
            stats = z_statistics(features, eval_env, config.z_norm_steps, config.seed)
            _atomic_write(out / ENCODER_DIR / NORMALIZATION_FILE,
                          (json.dumps(stats, indent=2) + "\n").encode("utf-8"))
    if isinstance(features, EncoderFeatures):
        stats = read_normalization(out / ENCODER_DIR)
        features.normalization = features.projection = None
        if stats is not None:
            features.use_normalization(stats)
    state = None
    if stored is not None:
        state = torch.load(out / STATE_FILE, weights_only=True)
    starts = list(state["episodes_started"]) if state is not None else [0] * config.envs
    venv = make_vec_env(options, features, config, starts, out / ENCODER_DIR if enc_dir is not None else None)
    try:
        policy_kwargs = dict(net_arch=dict(pi=list(config.net_arch), vf=list(config.net_arch)),
                             log_std_init=config.log_std_init)
        policy_type = "MlpPolicy"
        if identity["kind"] == "end-to-end":
            from .end_to_end import EndToEndTRPO
            from .end_to_end import policy_kwargs as e2e_kwargs

            policy_type, policy_kwargs = "MultiInputPolicy", e2e_kwargs(config.image_size, config.net_arch,
                                                                        config.log_std_init)
            TRPO = EndToEndTRPO
        from .vec_grouped import GroupedSubprocVecEnv, worker_acting

        if isinstance(venv, GroupedSubprocVecEnv):  # the grouped workers act the rollouts (acts_in_workers)
            TRPO = worker_acting(TRPO)
        if stored is None:
            model = TRPO(policy_type, venv, learning_rate=config.learning_rate, n_steps=config.n_steps,
                         batch_size=config.batch_size, gamma=config.gamma, gae_lambda=config.gae_lambda,
                         target_kl=config.target_kl, n_critic_updates=config.n_critic_updates,
                         cg_max_steps=config.cg_max_steps, policy_kwargs=policy_kwargs, seed=config.seed,
                         device=config.device, verbose=0)
            episodes: list[dict] = []
            evals: list[dict] = []
            updates = 0
        else:
            model = TRPO.load(out / SB3_FILE, env=venv, device=config.device)
            _set_rng_state(state["rng"])
            updates = int(stored["progress"]["updates"])
            episodes = _read_jsonl(out / EPISODES_FILE)[: int(stored["progress"]["episodes"])]
            evals = [e for e in _read_jsonl(out / EVAL_LOG_FILE) if e["update"] <= updates]
        if isinstance(model.observation_space, gym.spaces.Box) and features.dim != model.observation_space.shape[0]:
            raise ValueError(f"the policy takes {model.observation_space.shape[0]}-d observations, the features are "
                             f"{features.dim}-d")

        started = time.perf_counter()
        # the training's wall time over every session that worked on it; unknown (None) when a checkpoint
        # written before this counter existed is resumed
        seconds_before = 0.0 if stored is None else stored["progress"].get("seconds")
        sessions = 1 if stored is None else int(stored["progress"].get("sessions", 1)) + 1
        earlier: list[dict] = [] if stored is None else list(stored.get("earlier_code_versions", []))
        if stored is not None and stored["code_version"] not in earlier:
            earlier.append(stored["code_version"])
        steps_at_start = model.num_timesteps
        bar = tqdm(total=config.episodes, initial=min(len(episodes), config.episodes), desc="train-policy",
                   unit="ep", file=sys.stderr, disable=not progress, dynamic_ncols=True)

        def postfix() -> dict:
            recent = episodes[-20:]
            rate = (model.num_timesteps - steps_at_start) / max(time.perf_counter() - started, 1e-9)
            return {"return": f"{np.mean([e['episode_return'] for e in recent]):.0f}" if recent else "-",
                    "completed": f"{np.mean([e['outcome'] == 'completed' for e in recent]):.2f}" if recent else "-",
                    "steps/s": f"{rate:.0f}", "updates": updates}

        class Recorder(BaseCallback):
            def _on_step(self) -> bool:
                for i, done in enumerate(self.locals["dones"]):
                    if done:
                        episodes.append(_episode_record(self.locals["infos"][i], config.max_steps, reward_params,
                                                        len(episodes), i, self.model.num_timesteps))
                        if len(episodes) <= config.episodes:
                            bar.update()
                        bar.set_postfix(postfix(), refresh=False)
                return True

        recorder = Recorder()
        next_eval = ((evals[-1]["episodes"] // config.eval_interval) + 1) * config.eval_interval if evals \
            else config.eval_interval
        last_train: dict[str, float] = {}
        while len(episodes) < config.episodes:
            update_started = time.perf_counter()
            steps_before = model.num_timesteps
            model.learn(total_timesteps=1, callback=recorder, reset_num_timesteps=False, log_interval=None,
                        progress_bar=False)
            updates += 1
            last_train = {k.removeprefix("train/"): float(v) for k, v in model.logger.name_to_value.items()
                          if k.startswith("train/")}
            seconds = time.perf_counter() - update_started
            row = {"update": updates, "episodes": len(episodes), "timesteps": model.num_timesteps,
                   "steps_per_s": (model.num_timesteps - steps_before) / max(seconds, 1e-9), **last_train}
            if config.eval_episodes and (len(episodes) >= next_eval or len(episodes) >= config.episodes):
                row_eval = {"update": updates, "episodes": len(episodes), "timesteps": model.num_timesteps}
                for mode in ("deterministic", "stochastic"):
                    row_eval[mode] = evaluate_now(model.policy, features, eval_env, config.eval_episodes,
                                                  config.eval_seed, mode == "deterministic")
                model.policy.set_training_mode(False)
                evals.append(row_eval)
                while next_eval <= len(episodes):
                    next_eval += config.eval_interval
            seconds_total = None if seconds_before is None else seconds_before + time.perf_counter() - started
            _save(out, model, venv, config, identity, episodes, evals, updates, row, code, save_tensors,
                  eval_env.config.max_displacement,
                  {"seconds": seconds_total, "sessions": sessions, "earlier_code_versions": earlier})
            if on_update is not None:
                on_update(row, model)
            bar.set_postfix(postfix(), refresh=True)
        bar.close()
    finally:
        venv.close()
    meta = read_policy_metadata(out)
    return {"out_dir": str(out), "updates": meta["progress"]["updates"], "episodes": meta["progress"]["episodes"],
            "timesteps": meta["progress"]["timesteps"], "metrics": meta["metrics"], "encoder": identity,
            "last_eval": evals[-1] if evals else None,
            "seconds": round(time.perf_counter() - started, 2),
            "files": {name: str(out / name) for name in (CHECKPOINT_FILE, WEIGHTS_FILE, SB3_FILE, EPISODES_FILE,
                                                          EVAL_LOG_FILE, CURVE_FILE, CARD_FILE)}}


def _save(out: Path, model, venv, config: PolicyConfig, identity: dict, episodes: list[dict], evals: list[dict],
          updates: int, row: dict, code: dict, save_tensors, max_displacement: float,
          history: dict) -> None:
    import torch

    weights = save_tensors({k: v.detach().cpu().contiguous().clone() for k, v in model.policy.state_dict().items()})
    buf = io.BytesIO()
    model.save(buf)
    sb3_bytes = buf.getvalue()
    buf = io.BytesIO()
    torch.save({"rng": _rng_state(), "episodes_started": [int(x) for x in venv.get_attr("episodes_started")],
                "updates": updates}, buf)
    state_bytes = buf.getvalue()
    files = {WEIGHTS_FILE: _sha256(weights), SB3_FILE: _sha256(sb3_bytes), STATE_FILE: _sha256(state_bytes)}
    if identity["kind"] == "encoder":
        from vtdata.model_store import file_sha256

        for name in (*ENCODER_FILES, NORMALIZATION_FILE):
            if (out / ENCODER_DIR / name).is_file():
                files[f"{ENCODER_DIR}/{name}"] = file_sha256(out / ENCODER_DIR / name)
    stage = new_checkpoint_stage(out)  # the new checkpoint, committed below in one step
    _atomic_write(stage / WEIGHTS_FILE, weights)
    _atomic_write(stage / SB3_FILE, sb3_bytes)
    _atomic_write(stage / STATE_FILE, state_bytes)
    _atomic_write(stage / EPISODES_FILE, _jsonl(episodes))
    _atomic_write(stage / EVAL_LOG_FILE, _jsonl(evals))
    what = {"privileged": "privileged state", "end-to-end": "end-to-end encoder (trained by TRPO)"}.get(
        identity["kind"]) or f"frozen encoder z{identity['model_config'].get('z_dim')}"
    _plot_curve(episodes, evals, stage / CURVE_FILE, f"TRPO, {config.peg} peg, {what}")
    recent = episodes[-50:]
    metrics = {
        **row,
        "recent_episodes": len(recent),
        "recent_reward_percent": float(np.mean([e["reward_percent"] for e in recent])) if recent else None,
        "recent_completion_rate": float(np.mean([e["outcome"] == "completed" for e in recent])) if recent else None,
    }
    if evals:
        metrics["eval"] = {"episodes": evals[-1]["episodes"],
                           "deterministic": {k: evals[-1]["deterministic"][k] for k in
                                             ("completion_rate", "reward_percent_mean", *OUTCOME_LABELS)},
                           "stochastic": {k: evals[-1]["stochastic"][k] for k in
                                          ("completion_rate", "reward_percent_mean", *OUTCOME_LABELS)}}
    meta = {
        "kind": KIND,
        "format_version": FORMAT_VERSION,
        "algorithm": "TRPO (sb3-contrib)",
        "policy_config": config.to_dict(),
        "peg": config.peg,
        "image_size": config.image_size,
        "seed": config.seed,
        "encoder": identity,
        "observation": {"dim": int(model.observation_space.shape[0]) if model.observation_space.shape else
                        {k: list(v.shape) for k, v in model.observation_space.spaces.items()}, "kind": identity["kind"]},
        "action": {"space": "[-1, 1]^3, times max_displacement (m)", "max_displacement": max_displacement},
        "code_version": code,
        "progress": {"updates": updates, "episodes": len(episodes), "timesteps": int(model.num_timesteps),
                     "seconds": None if history["seconds"] is None else round(history["seconds"], 1),
                     "sessions": history["sessions"]},
        # the code versions of the sessions before the last one, when it was resumed (distinct, oldest first)
        "earlier_code_versions": history["earlier_code_versions"],
        "metrics": metrics,
        "files": files,
    }
    _atomic_write(stage / CHECKPOINT_FILE, (json.dumps(meta, indent=2, default=json_default) + "\n").encode("utf-8"))
    from .policy_card import render_policy_card

    commit_checkpoint(out, stage, CHECKPOINT_NAMES, finish=lambda folder: _atomic_write(
        folder / CARD_FILE, render_policy_card(folder, {"name": out.name}).encode("utf-8")))


__all__ = ["PolicyConfig", "train_policy", "load_policy", "PolicyRunner", "LoadedPolicy", "make_policy_runner",
           "PolicyExistsError", "PolicyMismatchError", "is_policy_dir", "read_policy_metadata"]
