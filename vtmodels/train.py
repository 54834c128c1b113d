"""Self-supervised training of the multimodal representation from a vt LeRobot v3.0 dataset.

``train(dataset, out_dir, config)`` splits the dataset by episode (``vtdata.loader.episode_split``), trains
``MultimodalModel`` with Adam on the training episodes only, evaluates every loss term on the validation
episodes after each epoch, and after each epoch commits a checkpoint in one atomic step (every file written into
a fresh folder and fsynced, then one rename switches ``out_dir/.checkpoint/current`` to it; each name below is a
link through that pointer, so a kill at any moment leaves the previous checkpoint or the new one, whole:
``vtdata.files.commit_checkpoint``):

* ``model.safetensors``  - the model weights;
* ``optimizer.pt``       - Adam state and the RNG states (torch, numpy, python), so that resume is exact;
* ``metrics.jsonl``      - one JSON line per completed epoch;
* ``loss_curves.png``    - train / val loss curves, total and per term;
* ``flow_examples.png``  - predicted vs true optical flow on validation frames;
* ``checkpoint.json``    - epoch completed, TrainConfig and ModelConfig,
  normalization stats, code version, dataset path / reference and immutable id, the split, latest metrics
  and the sha256 of the two binary files (checked on resume and load, so an interrupted save is detected);
* ``README.md``          - the model card, rendered from cards/model_card.md.

Order: the episodes are shuffled ``block_episodes`` at a time and the frames of a block shuffled, a function
of (seed, epoch) alone; the order is cut into global batches of ``batch_size``.

Inputs are normalized with statistics of the training split: per-axis mean/std of ``ft`` (over samples and
the 32 window steps), per-component mean/std of ``proprio`` and of ``action`` (std floored at 1e-6). ft,
ft_partner, proprio, proprio_partner and action are normalized before the model; the end-effector target
``ee_next`` with proprio's x, y, z statistics. Images are resized to the model's size when the dataset's
differ (RGB bilinear with antialiasing; depth, flow and its mask nearest, flow scaled to the new pixels).

Data parallel: with torch.distributed initialized (``vt train-repr --nproc N`` or torchrun) every rank takes
a contiguous share of each global batch; the loss denominators (rows, valid flow pixels, ...) are summed over
the ranks first, so each rank's loss is its part of the global batch mean, and the summed gradients are
those of one process on the whole batch. The PoE noise is drawn for the global batch on every rank (same
seed) and sliced. So N processes give the result of one process with the same global batch, up to float
summation order. gloo on CPU, nccl on CUDA.

Speed (CPU): the model and the images run in channels_last memory layout (oneDNN's fast convolutions; the
same computation), decoded episodes stay cached in memory across epochs (``cache_mb``), and the next batch
is assembled in a background thread while the current one trains.

``load_checkpoint(dir)`` gives the model (eval mode) and the metadata; ``FrozenEncoder(dir)`` is a frozen
module mapping a raw observation batch to z.
"""

from __future__ import annotations

import dataclasses
import functools
import io
import json
import math
import os
import queue
import random
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vtdata.files import atomic_write as _atomic_write
from vtdata.files import commit_checkpoint, lock_output, new_checkpoint_stage
from vtdata.files import rng_state as _rng_state
from vtdata.files import set_rng_state as _set_rng_state
from vtdata.files import sha256 as _sha256

from .losses import compute_losses, loss_denominators
from .model import ModelConfig, MultimodalModel

WEIGHTS_FILE = "model.safetensors"
OPTIMIZER_FILE = "optimizer.pt"
CHECKPOINT_FILE = "checkpoint.json"
METRICS_FILE = "metrics.jsonl"
CURVES_FILE = "loss_curves.png"
FLOW_FILE = "flow_examples.png"
CARD_FILE = "README.md"
EVAL_FILE = "eval.json"  # written by vt eval-repr; carried into later checkpoints
CHECKPOINT_NAMES = (WEIGHTS_FILE, OPTIMIZER_FILE, METRICS_FILE, CURVES_FILE, FLOW_FILE, CHECKPOINT_FILE, CARD_FILE,
                    EVAL_FILE)
LOCK_FILE = ".vt-lock"  # held by the process that trains into the folder
STD_FLOOR = 1e-6
FORMAT_VERSION = 1
# batch key -> (statistics, components): ee_next is normalized with proprio's x, y, z.
NORMALIZED_KEYS = {"ft": ("ft", None), "ft_partner": ("ft", None), "proprio": ("proprio", None),
                   "proprio_partner": ("proprio", None), "action": ("action", None), "ee_next": ("proprio", 3)}
STAT_KINDS = ("ft", "proprio", "action")
# Fields that may differ when resuming: they change how fast, not what is computed.
RESUMABLE_FIELDS = ("epochs", "num_workers")


class CheckpointExistsError(FileExistsError, ValueError):
    """out_dir already holds a checkpoint and resume was not asked for."""


class SchemaMismatchError(ValueError):
    """A dataset that cannot feed a model configuration (a missing modality or label, other shapes)."""


# ---------------------------------------------------------------------------------------------- config
def _whole(name: str, value, low: int) -> None:
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < low:
        raise ValueError(f"{name} must be a whole number >= {low}, got {value!r}")


@dataclass(frozen=True)
class TrainConfig:
    """Training configuration, validated on construction (ValueError naming the field).

    ``batch_size`` is the global batch (split over data-parallel ranks). ``block_episodes``: episodes
    shuffled together (the batches mix the frames of that many episodes). ``num_workers``: DataLoader
    processes per rank (0: batches are assembled in a thread of the training process, the right choice for
    a few cores; the order is the same either way).
    """

    model: ModelConfig = field(default_factory=ModelConfig)
    epochs: int = 20
    batch_size: int = 64
    lr: float = 1e-4
    val_fraction: float = 0.2
    seed: int = 1234
    block_episodes: int = 16
    num_workers: int = 0

    def __post_init__(self):
        if not isinstance(self.model, ModelConfig):
            raise ValueError(f"model must be a ModelConfig, got {type(self.model).__name__}")
        _whole("epochs", self.epochs, 1)
        _whole("batch_size", self.batch_size, 1)
        _whole("seed", self.seed, 0)
        _whole("block_episodes", self.block_episodes, 1)
        _whole("num_workers", self.num_workers, 0)
        if isinstance(self.lr, bool) or not isinstance(self.lr, (int, float)) or not math.isfinite(self.lr) \
                or self.lr <= 0:
            raise ValueError(f"lr must be a finite number > 0, got {self.lr!r}")
        if isinstance(self.val_fraction, bool) or not isinstance(self.val_fraction, (int, float)) \
                or not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be a number in [0, 1), got {self.val_fraction!r}")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["model"] = model_config_to_dict(self.model)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        d = dict(d)
        d["model"] = model_config_from_dict(d["model"])
        return cls(**d)


def model_config_to_dict(config: ModelConfig) -> dict[str, Any]:
    d = dataclasses.asdict(config)
    d["modalities"] = list(config.modalities)
    # models without vt's additions keep the dict (and the pipeline fingerprints) they had
    if not config.has_touch:
        d.pop("touch_weight")
    if not config.has_hole:
        d.pop("hole_weight")
    if not config.image_keypoints:
        d.pop("image_keypoints")
    if not config.coord_channels:
        d.pop("coord_channels")
    if config.hole_frame == "tip":
        d.pop("hole_frame")
    return d


def model_config_from_dict(d: dict[str, Any]) -> ModelConfig:
    d = dict(d)
    d["modalities"] = tuple(d["modalities"])
    return ModelConfig(**d)


def _config_differences(stored: dict, current: dict, prefix: str = "") -> list[str]:
    """Dotted names of the fields whose values differ (RESUMABLE_FIELDS excluded)."""
    out = []
    for key in sorted(set(stored) | set(current)):
        name = f"{prefix}{key}"
        if name in RESUMABLE_FIELDS:
            continue
        a, b = stored.get(key), current.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            out += _config_differences(a, b, prefix=f"{name}.")
        elif json.loads(json.dumps(a)) != json.loads(json.dumps(b)):
            out.append(name)
    return out


# ---------------------------------------------------------------------------------------------- dataset
def _dataset_path(dataset) -> tuple[Path, Any]:
    """(path, parsed ref or None) without hashing."""
    if isinstance(dataset, os.PathLike) or (isinstance(dataset, str) and Path(dataset).expanduser().is_dir()):
        path = Path(dataset).expanduser()
        if not path.is_dir():
            raise ValueError(f"dataset {str(dataset)!r} is not a directory")
        return path.resolve(), None
    if not isinstance(dataset, str):
        raise ValueError(f"dataset must be a directory or a NAME@VERSION reference, got {dataset!r}")
    from vtdata.store import LocalStore, parse_ref

    if "@" not in dataset:
        raise ValueError(f"dataset {dataset!r} is neither an existing directory nor a NAME@VERSION reference "
                         f"(see `vt datasets` for the local store's versions)")
    ref = parse_ref(dataset)
    if ref.is_hub:
        raise ValueError(f"dataset {dataset!r}: Hub references are not trained from directly; "
                         f"`vt pull {dataset} --to DIR` first and train from DIR")
    path, _ = LocalStore().resolve(ref)
    return Path(path), ref


def resolve_dataset(dataset) -> tuple[Path, str]:
    """(dataset directory, immutable id): a store ref's content hash, or ``content_hash`` of a directory."""
    from vtdata.store import LocalStore, content_hash

    path, ref = _dataset_path(dataset)
    if ref is not None:
        stored_path, immutable_id = LocalStore().resolve(ref)
        return Path(stored_path), immutable_id
    return path, content_hash(path)


def dataset_image_size(dataset) -> int:
    """The side of the dataset's (square) RGB images, from meta/info.json."""
    from vtdata import schema
    from vtdata.merge import read_info

    path, _ = _dataset_path(dataset)
    features = read_info(path)["features"]
    if schema.RGB not in features:
        raise SchemaMismatchError(f"{path} has no {schema.RGB} feature: it is not a vt dataset")
    shape = features[schema.RGB]["shape"]
    if shape[0] != shape[1]:
        raise ValueError(f"{path}: images are {shape[0]}x{shape[1]} px; the model needs square images")
    return int(shape[0])


def check_dataset_for_model(dataset, config: ModelConfig) -> dict[str, Any]:
    """meta/info.json of `dataset` if it can feed `config`; else SchemaMismatchError naming what is missing.

    Each modality needs its observation, the flow head needs the flow labels, alignment needs the misaligned
    partners, and every model needs the action, the contact label and the state (the end-effector target);
    the state and action sizes must be the model's.
    """
    from vtdata import schema
    from vtdata.merge import read_info

    path, _ = _dataset_path(dataset)
    features = read_info(path).get("features") or {}
    needs: dict[str, str] = {}
    for modality, key in (("rgb", schema.RGB), ("depth", schema.DEPTH), ("ft", schema.FORCE_TORQUE),
                          ("proprio", schema.STATE), ("tactile", schema.TACTILE)):
        if modality in config.modalities:
            needs[key] = f"the {modality} modality" + (
                " (collect with `vt collect --tactile`)" if modality == "tactile" else "")
    if config.has_flow:
        needs[schema.FLOW] = needs[schema.FLOW_MASK] = "the optical-flow head (rgb on)"
    if config.has_alignment:
        needs[schema.PARTNER] = "the alignment head (a vision and a haptic modality on)"
    needs[schema.ACTION] = "the action-conditioned heads"
    needs[schema.CONTACT_NEXT] = "the contact-next head"
    needs.setdefault(schema.STATE, "the end-effector target")
    missing = [f"{k} (for {why})" for k, why in needs.items() if k not in features]
    if missing:
        raise SchemaMismatchError(
            f"{path} lacks {'; '.join(missing)}. Switch the modality off with --modalities, or relabel the "
            f"dataset (`vt label`) / re-collect it with `vt collect`")
    for key, want, what in ((schema.STATE, config.proprio_dim, "proprio_dim"),
                            (schema.ACTION, config.action_dim, "action_dim")):
        have = int(np.prod(features[key].get("shape") or [0]))
        if have != want:
            raise SchemaMismatchError(f"{path}: {key} has {have} values, the model's {what} is {want}; the "
                                      f"model and the dataset come from different vt schemas")
    if schema.FORCE_TORQUE in needs and tuple(features[schema.FORCE_TORQUE].get("shape") or ())[-1:] != (6,):
        raise SchemaMismatchError(f"{path}: {schema.FORCE_TORQUE} is {features[schema.FORCE_TORQUE].get('shape')}"
                                  f", the F/T encoder needs (window, 6)")
    return {"path": str(path), "features": features}


def normalization_stats(root: str | os.PathLike, episodes) -> dict[str, list[float]]:
    """Mean/std of ft (per axis, over samples and window steps), proprio and action (per component) over
    `episodes`, read from the parquet columns; std floored at 1e-6. float32 values (lists, for JSON)."""
    from vtdata import schema
    from vtdata.loader import read_parquet_columns
    from vtdata.merge import column_to_numpy

    wanted = {int(e) for e in episodes}
    fts, states, actions = [], [], []
    for path in sorted(Path(root).glob("data/**/*.parquet")):
        table = read_parquet_columns(path, ["episode_index", schema.STATE, schema.FORCE_TORQUE, schema.ACTION])
        ep = column_to_numpy(table.column("episode_index")).astype(np.int64)
        keep = np.isin(ep, list(wanted))
        n = len(ep)
        if not keep.any():
            continue
        fts.append(column_to_numpy(table.column(schema.FORCE_TORQUE)).reshape(n, -1, 6)[keep].reshape(-1, 6))
        states.append(column_to_numpy(table.column(schema.STATE)).reshape(n, -1)[keep])
        actions.append(column_to_numpy(table.column(schema.ACTION)).reshape(n, -1)[keep])
    if not fts:
        raise ValueError(f"{root}: no rows for the training episodes {sorted(wanted)}")
    out = {}
    for kind, parts in (("ft", fts), ("proprio", states), ("action", actions)):
        a = np.concatenate(parts).astype(np.float64)
        out[f"{kind}_mean"] = [float(x) for x in a.mean(0).astype(np.float32)]
        out[f"{kind}_std"] = [float(x) for x in np.maximum(a.std(0), STD_FLOOR).astype(np.float32)]
    return out


def _stats_tensors(stats: dict) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    return {k: (torch.tensor(stats[f"{k}_mean"], dtype=torch.float32),
                torch.tensor(stats[f"{k}_std"], dtype=torch.float32)) for k in STAT_KINDS if f"{k}_mean" in stats}


def normalize_batch(batch: dict, stats: dict[str, tuple[torch.Tensor, torch.Tensor]]) -> dict:
    """A shallow copy of `batch` with ft, ft_partner, proprio, proprio_partner, action and ee_next normalized, and
    ``tip``: the raw proprio's first 3 (the tip's position, m), which a world-frame hole head subtracts."""
    out = dict(batch)
    if "proprio" in out and "tip" not in out:
        out["tip"] = out["proprio"][..., :3]
    for key, (kind, components) in NORMALIZED_KEYS.items():
        if key in out and kind in stats:
            mean, std = stats[kind]
            if components is not None:
                mean, std = mean[:components], std[:components]
            out[key] = (out[key] - mean.to(out[key])) / std.to(out[key])
    return out


def resize_batch(batch: dict, size: int) -> dict:
    """A shallow copy with rgb, depth, flow, flow_mask at size x size (unchanged when already so)."""
    out = dict(batch)
    image = next((batch[k] for k in ("rgb", "depth", "flow") if k in batch), None)
    have = tuple(image.shape[-2:]) if image is not None else (size, size)
    if have == (size, size):
        return out
    if "rgb" in out:
        out["rgb"] = F.interpolate(out["rgb"], size=(size, size), mode="bilinear", antialias=True,
                                   align_corners=False).clamp_(0.0, 1.0)
    for key in ("depth", "flow_mask"):
        if key in out:
            out[key] = F.interpolate(out[key], size=(size, size), mode="nearest")
    if "flow" in out:
        scale = torch.tensor([size / have[1], size / have[0]], dtype=out["flow"].dtype).view(1, 2, 1, 1)
        out["flow"] = F.interpolate(out["flow"], size=(size, size), mode="nearest") * scale
    return out


def prepare_batch(batch: dict, stats, config: ModelConfig, device: torch.device | str = "cpu",
                  channels_last: bool = True) -> dict:
    """A raw loader batch as the model takes it: resized, normalized, images channels_last, on `device`."""
    out = normalize_batch(resize_batch(batch, config.image_size), stats)
    device = torch.device(device)
    for key, value in out.items():
        if not isinstance(value, torch.Tensor):
            continue
        if value.device != device:
            value = value.to(device, non_blocking=True)
        if channels_last and key in ("rgb", "depth") and value.dim() == 4:
            value = value.contiguous(memory_format=torch.channels_last)
        out[key] = value
    return out


# ---------------------------------------------------------------------------------------------- files




def _weights_bytes(model: nn.Module) -> bytes:
    from safetensors.torch import save

    return save({k: v.detach().cpu().contiguous().clone() for k, v in model.state_dict().items()})


def _read_checked(directory: Path, name: str, expected: str | None) -> bytes:
    path = directory / name
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: the checkpoint in {directory} is incomplete")
    data = path.read_bytes()
    if expected is not None and _sha256(data) != expected:
        raise RuntimeError(f"{path} does not match {directory / CHECKPOINT_FILE} (sha256 differs): the run was "
                           f"interrupted while saving or the file was changed; the checkpoint cannot be used")
    return data


def read_metadata(directory: str | os.PathLike) -> dict[str, Any]:
    path = Path(directory) / CHECKPOINT_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: {directory} holds no training checkpoint "
                                f"(train one with `vt train-repr`)")
    return json.loads(path.read_text(encoding="utf-8"))






def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def _save_figure(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    _atomic_write(path, buf.getvalue())


def _plot_curves(history: list[dict], path: Path) -> None:
    from matplotlib.ticker import MaxNLocator

    terms = [k.removeprefix("train_") for k in history[0] if k.startswith("train_") and k != "train_samples"]
    terms = ["total"] + [t for t in terms if t != "total"]
    cols = min(4, len(terms))
    rows = math.ceil(len(terms) / cols)
    fig = _figure(3.2 * cols, 2.6 * rows)
    epochs = [h["epoch"] for h in history]
    for i, term in enumerate(terms):
        ax = fig.add_subplot(rows, cols, i + 1)
        ax.plot(epochs, [h[f"train_{term}"] for h in history], marker="o", label="train")
        if f"val_{term}" in history[0]:
            ax.plot(epochs, [h[f"val_{term}"] for h in history], marker="o", label="val")
        ax.set_title(term)
        ax.set_xlabel("epoch")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        if i == 0:
            ax.legend()
    fig.tight_layout()
    _save_figure(fig, path)


def flow_to_rgb(flow: np.ndarray, max_magnitude: float) -> np.ndarray:
    """(2, H, W) flow -> (H, W, 3) colours: hue = direction, brightness = magnitude / max_magnitude."""
    from matplotlib.colors import hsv_to_rgb

    u, v = flow[0], flow[1]
    hsv = np.stack([(np.arctan2(v, u) / (2 * np.pi)) % 1.0, np.ones_like(u),
                    np.clip(np.hypot(u, v) / max(max_magnitude, 1e-6), 0.0, 1.0)], axis=-1)
    return hsv_to_rgb(hsv)


def _plot_flow_examples(model: MultimodalModel, batch: dict, stats, path: Path, device) -> None:
    """RGB, true flow, predicted flow and endpoint error of a few validation frames."""
    model.eval()
    with torch.no_grad():
        out = model(prepare_batch(batch, stats, model.config, device))
    size = model.config.image_size
    target = resize_batch(batch, size)
    pred = out["flow"].float().cpu().numpy()
    true = target["flow"].numpy()
    mask = target["flow_mask"].numpy()[:, 0] > 0.5
    rows = pred.shape[0]
    fig = _figure(10.0, 2.6 * rows)
    for r in range(rows):
        scale = float(np.percentile(np.hypot(true[r, 0], true[r, 1])[mask[r]], 99)) if mask[r].any() else 1.0
        epe = np.hypot(*(pred[r] - true[r]))
        panels = [(target["rgb"][r].permute(1, 2, 0).numpy(), "RGB (t)"),
                  (flow_to_rgb(true[r] * mask[r], scale), "true flow"),
                  (flow_to_rgb(pred[r], scale), "predicted flow"),
                  (epe * mask[r], f"EPE, mean {epe[mask[r]].mean() if mask[r].any() else 0:.2f} px")]
        for c, (image, title) in enumerate(panels):
            ax = fig.add_subplot(rows, 4, r * 4 + c + 1)
            ax.imshow(image, cmap="magma" if image.ndim == 2 else None)
            ax.set_title(title, fontsize=9)
            ax.axis("off")
    fig.tight_layout()
    _save_figure(fig, path)


def _write_card(out: Path, name: str | None = None) -> None:
    try:
        from vtdata.model_cards import render_model_card
    except ImportError:  # the card renderer is optional for training itself
        return
    _atomic_write(out / CARD_FILE, render_model_card(out, {"name": name} if name else None).encode("utf-8"))


def _lock(out: Path):
    """One training process per output folder (OutputBusyError otherwise)."""
    return lock_output(out / LOCK_FILE, f"{out}")


# ---------------------------------------------------------------------------------------------- distributed
@dataclass
class _Dist:
    rank: int = 0
    world: int = 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def all_sum(self, tensor: torch.Tensor) -> torch.Tensor:
        if self.world > 1:
            torch.distributed.all_reduce(tensor)
        return tensor

    def barrier(self) -> None:
        if self.world > 1:
            torch.distributed.barrier()

    def rows(self, n: int) -> tuple[int, int]:
        """[lo, hi): this rank's contiguous share of a global batch of n rows (the first ranks get the extra)."""
        w, r = self.world, self.rank
        lo = r * (n // w) + min(r, n % w)
        return lo, lo + n // w + (1 if r < n % w else 0)

    def shard(self, indices: list[int]) -> list[int]:
        """This rank's share of a global batch of sample indices."""
        lo, hi = self.rows(len(indices))
        return indices[lo:hi]


def _current_dist() -> _Dist:
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return _Dist(torch.distributed.get_rank(), torch.distributed.get_world_size())
    return _Dist()


def init_distributed_from_env(device: str = "cpu") -> _Dist:
    """Join the process group torchrun describes (RANK, WORLD_SIZE, MASTER_ADDR/PORT); a no-op without it."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not torch.distributed.is_initialized():
        backend = "nccl" if str(device).startswith("cuda") else "gloo"
        torch.distributed.init_process_group(backend, init_method="env://")
    return _current_dist()


def _all_reduce_grads(params: list[nn.Parameter], dist: _Dist) -> None:
    if dist.world == 1:
        return
    grads = [p.grad if p.grad is not None else torch.zeros_like(p) for p in params]
    flat = torch.cat([g.reshape(-1) for g in grads])
    torch.distributed.all_reduce(flat)
    offset = 0
    for p, g in zip(params, grads):
        n = g.numel()
        chunk = flat[offset:offset + n].view(g.shape)
        if p.grad is None:
            p.grad = chunk.clone()
        else:
            p.grad.copy_(chunk)
        offset += n


# ---------------------------------------------------------------------------------------------- batches
def _collate(samples, indices: list[int]) -> dict | None:
    if not indices:
        return None
    return torch.utils.data.default_collate([samples[i] for i in indices])


def _prefetched(make: Callable[[Any], Any], items: list, depth: int = 2) -> Iterator:
    """make(item) for each item, computed one or two ahead in a background thread (same order)."""
    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    done = object()

    def work():
        try:
            for item in items:
                if stop.is_set():
                    return
                q.put((True, make(item)))
            q.put((True, done))
        except BaseException as exc:  # noqa: BLE001 - re-raised in the consumer
            q.put((False, exc))

    thread = threading.Thread(target=work, name="vt-batches", daemon=True)
    thread.start()
    try:
        while True:
            ok, value = q.get()
            if not ok:
                raise value
            if value is done:
                return
            yield value
    finally:
        stop.set()
        while thread.is_alive():  # unblock a producer waiting on a full queue
            try:
                q.get_nowait()
            except queue.Empty:
                thread.join(timeout=0.05)


def iterate_batches(samples, shards: list[list[int]], num_workers: int = 0) -> Iterable[dict | None]:
    """Collated batches of `shards` (lists of sample indices; an empty one gives None), in order."""
    if num_workers == 0:
        return _prefetched(lambda idx: _collate(samples, idx), shards)
    from torch.utils.data import DataLoader

    from vtdata.files import dataloader_worker_init

    loader = DataLoader(samples, batch_sampler=[s for s in shards if s], num_workers=num_workers,
                        multiprocessing_context="spawn", persistent_workers=False,
                        worker_init_fn=functools.partial(dataloader_worker_init, os.getpid()))
    it = iter(loader)
    return (next(it) if s else None for s in shards)


def epoch_batches(samples, batch_size: int, *, shuffle: bool, seed: int, epoch: int,
                  block_episodes: int) -> list[list[int]]:
    """The global batches (lists of sample indices) of one epoch: a function of (seed, epoch) alone."""
    from vtdata.loader import EpisodeBlockSampler

    sampler = EpisodeBlockSampler(samples, block_episodes=block_episodes, shuffle=shuffle, seed=seed)
    sampler.set_epoch(epoch)
    order = list(sampler)
    return [order[i:i + batch_size] for i in range(0, len(order), batch_size)]


def _denominator_keys(config: ModelConfig) -> tuple[str, ...]:
    keys = ["rows"]
    if config.has_flow:
        keys += ["flow_pixels", "pixels"]
    if config.has_alignment:
        keys.append("partner_rows")
    if config.has_touch:
        keys.append("touch_rows")
    if config.has_hole:
        keys.append("hole_rows")
    return tuple(keys)


def _global_terms(model: MultimodalModel, shard: dict | None, stats, config: ModelConfig, dist: _Dist,
                  device, noise: tuple[torch.Tensor, torch.Tensor] | None) -> dict:
    """This rank's loss terms as shares of the global batch mean (empty for an empty shard)."""
    keys = _denominator_keys(config)
    if shard is not None:
        den = loss_denominators(shard, config)
        local = torch.stack([den[k] for k in keys]).to(torch.float64)
    else:
        local = torch.zeros(len(keys), dtype=torch.float64)
    total = dist.all_sum(local.clone())
    if shard is None:
        return {}
    batch = prepare_batch(shard, stats, config, device)
    if noise is not None:
        batch["z_noise"], batch["z_noise_partner"] = (n.to(device) for n in noise)
    return compute_losses(model(batch), batch, config, {k: total[i].to(device) for i, k in enumerate(keys)})


def _noise_for(config: ModelConfig, global_rows: int, lo: int, hi: int, training: bool):
    """Rows lo:hi of one N(0, I) draw per global batch (two: aligned and misaligned pair), PoE training only."""
    if config.fusion != "poe" or not training:
        return None
    draw = torch.randn(2, global_rows, config.z_dim)
    return draw[0, lo:hi], draw[1, lo:hi]


def _run_epoch(model, samples, batches, stats, config: ModelConfig, dist: _Dist, device, *, num_workers: int,
               optimizer=None, on_batch=None, epoch: int = 0, bar=None) -> tuple[dict[str, float], int]:
    """One pass over `batches`; trains when an optimizer is given. (Mean terms over the pass, samples)."""
    training = optimizer is not None
    model.train(training)
    params = [p for p in model.parameters() if p.requires_grad]
    shards = [dist.shard(b) for b in batches]
    term_names = _term_names(config)
    sums = dict.fromkeys(term_names, 0.0)
    count = 0
    started = time.perf_counter()
    for global_idx, shard in zip(batches, iterate_batches(samples, shards, num_workers)):
        noise = _noise_for(config, len(global_idx), *dist.rows(len(global_idx)), training)
        if shard is not None and on_batch is not None:
            on_batch(epoch, shard)
        with torch.set_grad_enabled(training):
            terms = _global_terms(model, shard, stats, config, dist, device, noise)
        if training:
            optimizer.zero_grad(set_to_none=True)
            if terms:
                terms["total"].backward()
            _all_reduce_grads(params, dist)
            optimizer.step()
        values = dist.all_sum(torch.stack([terms[k].detach().double().cpu() if k in terms
                                           else torch.zeros((), dtype=torch.float64) for k in term_names]))
        n = len(global_idx)
        for k, v in zip(term_names, values.tolist()):
            sums[k] += v * n
        count += n
        if bar is not None:
            bar.update(n)
            bar.set_postfix(loss=f"{sums['total'] / count:.4f}", flow=f"{sums.get('flow', 0.0) / count:.3f}",
                            contact=f"{sums['contact'] / count:.3f}",
                            sps=f"{count / max(time.perf_counter() - started, 1e-9):.1f}")
    return {k: v / max(count, 1) for k, v in sums.items()}, count


def _term_names(config: ModelConfig) -> list[str]:
    names = ["contact", "ee", "total"]
    if config.has_flow:
        names += ["flow", "flow_mask"]
    if config.has_alignment:
        names += ["align", "misalign"]
    if config.fusion == "poe":
        names.append("kl")
    if config.has_touch:
        names.append("touch")
    if config.has_hole:
        names.append("hole")
    return sorted(names)


# ---------------------------------------------------------------------------------------------- training
def default_cache_mb(world: int = 1) -> float:
    """Decoded-episode cache per process: half of the memory available now, shared by `world` processes,
    at most 64 GiB (so that a whole 20k-frame dataset at 128 px, ~5 GB, stays decoded across epochs)."""
    available = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                available = int(line.split()[1]) / 1024
    except OSError:
        pass
    if available is None:
        return 2048.0
    return float(max(512.0, min(available * 0.5 / max(world, 1), 65536.0)))


def _device(device: str | None) -> torch.device:
    if device in (None, "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(f"device {device!r} is not a torch device; use cpu, cuda, cuda:N or auto") from None
    if dev.type not in ("cpu", "cuda"):
        raise ValueError(f"device {device!r}: vt trains on cpu or cuda; use cpu, cuda, cuda:N or auto")
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {device!r} was asked for but CUDA is not available here; use --device cpu")
    return dev


def train(dataset, out_dir: str | os.PathLike, config: TrainConfig, *, resume: bool = False,
          progress: bool = True, on_batch: Callable[[int, dict], None] | None = None,
          cache_mb: float | None = None, device: str | None = "cpu") -> dict[str, Any]:
    """Train (or, with resume, continue training) and return a summary dict.

    `dataset`: a dataset directory or a local-store ``NAME@VERSION`` reference. `on_batch(epoch, batch)`,
    if given, is called with every raw training batch (this rank's share) before its optimizer step.
    With resume=True a checkpoint in out_dir is continued up to ``config.epochs`` (config and dataset id must
    match the stored ones, except epochs / num_workers); without a checkpoint there it starts afresh. Without
    resume an out_dir holding a checkpoint raises CheckpointExistsError and nothing is written.
    Runs data-parallel when torch.distributed is initialized (see the module docstring).
    """
    from tqdm import tqdm

    from vtdata.loader import TrainingSamples, episode_split
    from vtdata.provenance import code_version

    if not isinstance(config, TrainConfig):
        raise ValueError(f"config must be a TrainConfig, got {type(config).__name__}")
    dist = _current_dist()
    dev = _device(device)
    out = Path(out_dir).expanduser()
    has_checkpoint = (out / CHECKPOINT_FILE).exists() or (out / WEIGHTS_FILE).exists()
    if has_checkpoint and not resume:
        raise CheckpointExistsError(f"{out} already holds a training checkpoint; pass resume=True (--resume) to "
                                    f"continue it or choose another output directory")
    lock = _lock(out) if dist.is_main and out.is_dir() else None  # before its checkpoint is read
    from vtdata import schema

    dataset_features = check_dataset_for_model(dataset, config.model)["features"]
    path, immutable_id = resolve_dataset(dataset)
    parsed = _dataset_path(dataset)[1]
    reference = str(parsed) if parsed is not None else None
    stored = read_metadata(out) if resume and (out / CHECKPOINT_FILE).exists() else None
    if resume and has_checkpoint and stored is None:
        raise RuntimeError(f"{out} holds {WEIGHTS_FILE} but no {CHECKPOINT_FILE}: an interrupted first save; "
                           f"remove the directory and train again")
    if stored is not None:
        diffs = _config_differences(stored["train_config"], config.to_dict())
        if stored["dataset"]["immutable_id"] != immutable_id:
            diffs.append("dataset.immutable_id")
        if diffs:
            raise ValueError(f"cannot resume {out}: {', '.join(diffs)} differ(s) from the checkpoint's "
                             f"(stored train_config / dataset); use the same settings or a new output directory")

    model_cfg = config.model
    if stored is not None:
        train_eps, val_eps = stored["split"]["train"], stored["split"]["val"]
        stats_lists = stored["normalization"]
    else:
        train_eps, val_eps = episode_split(path, config.val_fraction, config.seed)
        stats_lists = normalization_stats(path, train_eps)
    if set(train_eps) & set(val_eps):
        raise AssertionError(f"train and validation episodes overlap: {sorted(set(train_eps) & set(val_eps))}")
    stats = _stats_tensors(stats_lists)
    train_set = set(int(e) for e in train_eps)
    cache = float(cache_mb) if cache_mb is not None else default_cache_mb(dist.world)
    train_samples = TrainingSamples(path, episodes=train_eps, cache_mb=cache)
    val_samples = TrainingSamples(path, episodes=val_eps, cache_mb=max(cache * 0.25, 256.0)) if val_eps else None

    torch.manual_seed(config.seed)
    np.random.seed(config.seed)
    random.seed(config.seed)
    model = MultimodalModel(model_cfg).to(dev)
    if dev.type == "cpu":
        model = model.to(memory_format=torch.channels_last)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    start = 0
    history: list[dict] = []
    if stored is not None:
        from safetensors.torch import load

        files = stored["files"]
        model.load_state_dict(load(_read_checked(out, WEIGHTS_FILE, files[WEIGHTS_FILE])), strict=True)
        state = torch.load(io.BytesIO(_read_checked(out, OPTIMIZER_FILE, files[OPTIMIZER_FILE])),
                           weights_only=True, map_location=dev)
        optimizer.load_state_dict(state["optimizer"])
        _set_rng_state(state["rng"])
        start = int(stored["epoch"])
        if (out / METRICS_FILE).is_file():
            lines = (out / METRICS_FILE).read_text(encoding="utf-8").splitlines()
            history = [m for m in (json.loads(x) for x in lines if x.strip()) if m["epoch"] <= start]
    if dist.is_main:
        out.mkdir(parents=True, exist_ok=True)
        lock = lock or _lock(out)  # noqa: F841  (held until train returns)
    dist.barrier()
    example_batch = _collate(val_samples, list(range(0, len(val_samples), max(1, len(val_samples) // 4)))[:4]) \
        if val_samples is not None else None

    def check_split(epoch: int, batch: dict) -> None:
        seen = set(batch["episode_index"].tolist())
        if not seen <= train_set:  # explicit: survives python -O
            raise AssertionError(f"validation episodes {sorted(seen - train_set)} reached the optimizer")
        if on_batch is not None:
            on_batch(epoch, batch)

    meta = stored or {}
    for epoch in range(start, config.epochs):
        started = time.perf_counter()
        batches = epoch_batches(train_samples, config.batch_size, shuffle=True, seed=config.seed, epoch=epoch,
                                block_episodes=config.block_episodes)
        bar = tqdm(total=len(train_samples), desc=f"epoch {epoch + 1}/{config.epochs}", unit="sample",
                   file=sys.stderr, disable=not (progress and dist.is_main), leave=False)
        train_terms, count = _run_epoch(model, train_samples, batches, stats, model_cfg, dist, dev,
                                        num_workers=config.num_workers, optimizer=optimizer,
                                        on_batch=check_split, epoch=epoch + 1, bar=bar)
        bar.close()
        train_seconds = time.perf_counter() - started
        metrics: dict[str, Any] = {"epoch": epoch + 1}
        metrics.update({f"train_{k}": v for k, v in train_terms.items()})
        if val_samples is not None:
            val_batches = epoch_batches(val_samples, config.batch_size, shuffle=False, seed=config.seed, epoch=0,
                                        block_episodes=config.block_episodes)
            val_terms, _ = _run_epoch(model, val_samples, val_batches, stats, model_cfg, dist, dev,
                                      num_workers=config.num_workers)
            metrics.update({f"val_{k}": v for k, v in val_terms.items()})
        metrics.update(train_samples=count, val_samples=len(val_samples) if val_samples is not None else 0,
                       samples_per_s=count / max(train_seconds, 1e-9), seconds=time.perf_counter() - started)
        history.append(metrics)

        if dist.is_main:
            weights = _weights_bytes(model)
            buf = io.BytesIO()
            torch.save({"optimizer": optimizer.state_dict(), "rng": _rng_state(), "epoch": epoch + 1}, buf)
            opt_bytes = buf.getvalue()
            stage = new_checkpoint_stage(out)  # the new checkpoint, committed below in one step
            _atomic_write(stage / WEIGHTS_FILE, weights)
            _atomic_write(stage / OPTIMIZER_FILE, opt_bytes)
            _atomic_write(stage / METRICS_FILE, "".join(json.dumps(m) + "\n" for m in history).encode("utf-8"))
            _plot_curves(history, stage / CURVES_FILE)
            every = max(1, config.epochs // 5)  # the figure costs about a second: a few times a run
            if example_batch is not None and model_cfg.has_flow and ((epoch + 1) % every == 0
                                                                     or epoch + 1 == config.epochs):
                _plot_flow_examples(model, example_batch, stats, stage / FLOW_FILE, dev)
            meta = {
                "format_version": FORMAT_VERSION,
                "epoch": epoch + 1,
                "train_config": config.to_dict(),
                "model_config": model_config_to_dict(model_cfg),
                "normalization": stats_lists,
                "code_version": code_version(),
                "dataset": {"path": str(path), "immutable_id": immutable_id, "reference": reference},
                **({"tactile_size": list(schema.tactile_size_of(dataset_features))}
                   if "tactile" in model_cfg.modalities else {}),
                "split": {"train": [int(e) for e in train_eps], "val": [int(e) for e in val_eps],
                          "val_fraction": config.val_fraction, "seed": config.seed},
                "world_size": dist.world,
                "device": str(dev),
                "metrics": metrics,
                "files": {WEIGHTS_FILE: _sha256(weights), OPTIMIZER_FILE: _sha256(opt_bytes)},
            }
            _atomic_write(stage / CHECKPOINT_FILE, (json.dumps(meta, indent=2) + "\n").encode("utf-8"))
            commit_checkpoint(out, stage, CHECKPOINT_NAMES, finish=lambda folder: _write_card(folder, out.name))
            if progress:
                shown = ", ".join(f"{k} {v:.4f}" for k, v in metrics.items() if k.endswith("_total"))
                print(f"epoch {epoch + 1}/{config.epochs}: {shown}, {metrics['samples_per_s']:.1f} samples/s",
                      file=sys.stderr)
        else:
            meta = {"epoch": epoch + 1, "metrics": metrics}
        dist.barrier()

    return {
        "out_dir": str(out),
        "epochs_completed": int(meta.get("epoch", start)),
        "metrics": meta.get("metrics"),
        "dataset": {"path": str(path), "immutable_id": immutable_id, "reference": reference},
        "split": {"train": [int(e) for e in train_eps], "val": [int(e) for e in val_eps]},
        "world_size": dist.world,
        "files": {name: str(out / name) for name in (WEIGHTS_FILE, OPTIMIZER_FILE, CHECKPOINT_FILE, METRICS_FILE,
                                                      CURVES_FILE)},
    }


def _spawned_rank(rank: int, world: int, init_file: str, result_file: str, args: tuple, kwargs: dict,
                  parent_pid: int | None = None) -> None:
    if parent_pid is not None:  # a rank ends with the process that started it (kill -9 included)
        from vtdata.files import die_with_parent

        die_with_parent(parent_pid)
    torch.set_num_threads(max(1, (os.cpu_count() or 1) // world))
    torch.distributed.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world)
    try:
        result = train(*args, **kwargs)
        if rank == 0:
            Path(result_file).write_text(json.dumps(result), encoding="utf-8")
    finally:
        torch.distributed.destroy_process_group()


def train_multiprocess(dataset, out_dir: str | os.PathLike, config: TrainConfig, nproc: int, **kwargs) -> dict:
    """``train`` data-parallel over `nproc` CPU processes on this machine (gloo), each with cores // nproc
    threads. Bad input is reported before any process starts; the result is rank 0's."""
    _whole("nproc", nproc, 1)
    if nproc == 1:
        return train(dataset, out_dir, config, **kwargs)
    out = Path(out_dir).expanduser()
    if ((out / CHECKPOINT_FILE).exists() or (out / WEIGHTS_FILE).exists()) and not kwargs.get("resume"):
        raise CheckpointExistsError(f"{out} already holds a training checkpoint; pass --resume to continue it "
                                    f"or choose another output directory")
    check_dataset_for_model(dataset, config.model)
    resolve_dataset(dataset)
    if str(kwargs.get("device") or "cpu").startswith("cuda"):
        raise ValueError("--nproc starts CPU processes; for several GPUs use torchrun (one process per GPU)")
    kwargs = dict(kwargs, device="cpu")
    import torch.multiprocessing as mp

    from vtdata.files import LOCK_HELD_ENV

    out.mkdir(parents=True, exist_ok=True)
    lock = _lock(out)  # held here for the ranks (rank 0 writes): a second run refuses before it starts any
    held = os.environ.get(LOCK_HELD_ENV)
    os.environ[LOCK_HELD_ENV] = f"{os.getpid()}:{(out / LOCK_FILE).absolute()}"
    try:
        with tempfile.TemporaryDirectory(prefix="vt-ddp-") as tmp:
            result_file = os.path.join(tmp, "result.json")
            mp.start_processes(_spawned_rank, args=(nproc, os.path.join(tmp, "init"), result_file,
                                                    (dataset, out_dir, config), kwargs, os.getpid()),
                               nprocs=nproc, join=True, start_method="spawn")
            return json.loads(Path(result_file).read_text(encoding="utf-8"))
    finally:
        if held is None:
            os.environ.pop(LOCK_HELD_ENV, None)
        else:
            os.environ[LOCK_HELD_ENV] = held
        lock.release()


# ---------------------------------------------------------------------------------------------- loading
def load_checkpoint(directory: str | os.PathLike) -> tuple[MultimodalModel, dict[str, Any]]:
    """(model in eval mode with the stored config and weights, checkpoint.json metadata)."""
    from safetensors.torch import load

    directory = Path(directory)
    meta = read_metadata(directory)
    try:
        config = model_config_from_dict(meta["model_config"])
    except TypeError as exc:  # a field this version of vt does not know
        raise ValueError(f"{directory / CHECKPOINT_FILE}: its model config does not fit this version of vt ({exc}); "
                         f"use the vt version that trained it (code_version in the file)") from None
    model = MultimodalModel(config)
    weights = _read_checked(directory, WEIGHTS_FILE, meta.get("files", {}).get(WEIGHTS_FILE))
    check_weights_fit(model, load(weights), directory)
    model.load_state_dict(load(weights), strict=True)
    model.eval()
    return model, meta


# the options whose layers a checkpoint's weights must have (parameter-name fragment -> option)
_OPTION_LAYERS = (("keypoints.", "image_keypoints"), ("hole_head.", "hole_weight"), ("touch_head.", "touch_weight"))


def check_weights_fit(model: nn.Module, state: dict, directory) -> None:
    """ValueError naming the model option when a checkpoint's weights do not fit the model its config builds
    (e.g. a config asking for keypoint layers that the paper-model weights do not have)."""
    want, have = set(model.state_dict()), set(state)
    missing, extra = sorted(want - have), sorted(have - want)
    shapes = sorted(k for k in want & have if tuple(model.state_dict()[k].shape) != tuple(state[k].shape))
    if not (missing or extra or shapes):
        return
    options = sorted({opt for frag, opt in _OPTION_LAYERS for k in missing + extra if frag in k})
    if any(k.startswith("encoders.") and k.endswith("convs.0.0.weight") for k in shapes):
        options.append("coord_channels")
    if any(k.endswith(".out.weight") for k in shapes):
        options.append("image_keypoints / z_dim")
    what = f" ({', '.join(options)})" if options else ""
    raise ValueError(f"{directory}: the weights do not fit the model its config describes{what}: "
                     + "; ".join(x for x in (f"missing {', '.join(missing[:4])}" if missing else "",
                                             f"unexpected {', '.join(extra[:4])}" if extra else "",
                                             f"other shapes {', '.join(shapes[:4])}" if shapes else "") if x)
                     + ". The option was not used to train these weights: train a model with it (`vt train-repr "
                       "...`) or leave it out")


class FrozenEncoder(nn.Module):
    """The trained representation, frozen: ``forward(batch) -> z`` (B, z_dim).

    Applies the checkpoint's normalization to ft / proprio and runs ``model.encode`` (PoE: the mean) under
    torch.no_grad. Always in eval mode (``train()`` keeps it there); no parameter requires grad.
    """

    def __init__(self, directory: str | os.PathLike):
        super().__init__()
        model, meta = load_checkpoint(directory)
        self.model = model
        self.metadata = meta
        self.config: ModelConfig = model.config
        stats = _stats_tensors(meta["normalization"])
        for kind, (mean, std) in stats.items():
            self.register_buffer(f"{kind}_mean", mean)
            self.register_buffer(f"{kind}_std", std)
        for p in self.parameters():
            p.requires_grad_(False)
        super().train(False)
        # traced: encode through a frozen TorchScript trace on the CPU (vtrl's policy features turn it on)
        self.traced = False
        self._traces: dict = {}

    @property
    def z_dim(self) -> int:
        return self.config.z_dim

    def train(self, mode: bool = True) -> "FrozenEncoder":
        return super().train(False)

    def forward(self, batch: dict) -> torch.Tensor:
        """z (B, z_dim) of a batch, or (z_dim,) of one observation (rgb (3, H, W), ...), without gradients.

        Keys as :class:`vtdata.loader.TrainingSamples` gives them (rgb in [0, 1], depth in m, raw ft and
        proprio); images of another size are resized to the model's.
        """
        keys = self.config.modalities
        missing = [k for k in keys if k not in batch]
        if missing:
            raise KeyError(f"observation lacks {missing}; the encoder was trained on {list(keys)}")
        x = {k: torch.as_tensor(batch[k], dtype=torch.float32) for k in keys}
        single = x[keys[0]].dim() == {"rgb": 3, "depth": 3, "ft": 2, "proprio": 1, "tactile": 4}[keys[0]]
        if single:
            x = {k: v.unsqueeze(0) for k, v in x.items()}
        stats = {k: (getattr(self, f"{k}_mean"), getattr(self, f"{k}_std")) for k in STAT_KINDS
                 if hasattr(self, f"{k}_mean")}
        device = next(self.model.parameters()).device
        with torch.no_grad():
            if self.traced and device.type == "cpu":
                z = self._traced_encode(x, stats)
            else:
                z = self.model.encode(prepare_batch(x, stats, self.config, device,
                                                    channels_last=device.type == "cpu"), sample=False)
        return z[0] if single else z

    def _traced_encode(self, x: dict, stats: dict) -> torch.Tensor:
        """prepare_batch + model.encode through a TorchScript trace, frozen, one per input shape (the same
        numbers: the weights and statistics never change; at batch 1 on a CPU the per-module Python
        overhead is gone: vt bench policy's features 2.17 -> 1.59 ms an observation for the 64 px model)."""
        import warnings

        keys = self.config.modalities
        shape = tuple(tuple(x[k].shape) for k in keys)
        fn = self._traces.get(shape)
        if fn is None:
            model, config = self.model, self.config

            class _Encode(nn.Module):
                def __init__(self):
                    super().__init__()
                    self.model = model

                def forward(self, *tensors):
                    batch = prepare_batch(dict(zip(keys, tensors)), stats, config, "cpu", channels_last=False)
                    return self.model.encode(batch, sample=False)

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                fn = torch.jit.freeze(torch.jit.trace(_Encode().eval(), tuple(x[k] for k in keys),
                                                      check_trace=False))
            self._traces[shape] = fn
        return fn(*(x[k] for k in keys))
