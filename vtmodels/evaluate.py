"""Held-out evaluation of a trained representation: ``evaluate(model_dir, dataset) -> dict``.

Which frames: when `dataset` is the one the model was trained on (same immutable id), the checkpoint's
validation episodes; otherwise every episode of `dataset` (none of it was trained on, as far as the model's
lineage says). The model runs in eval mode (PoE: the mean of z), in batches, without gradients.

Metrics, each next to the baseline that needs no model:

* flow: endpoint error ||flow_pred - flow|| in pixels (of the model's image size) averaged over the pixels
  whose flow label is valid (flow_mask == 1), next to the zero-flow baseline (the mean ||flow|| over the
  same pixels); ``flow_epe_ratio`` = EPE / baseline.
* contact in the next control cycle: accuracy and F1 (positive = contact) of logit > 0, next to the
  majority baseline (always the most frequent class of these frames: its accuracy and F1).
* alignment: accuracy on the aligned pairs (label 1, every frame) and on the misaligned pairs (label 0, the
  frames with a partner), and over both together.
* end effector: mean error ||ee_pred - ee_next|| in mm, next to the "no motion" baseline (the current
  position as the prediction).
* hindsight touch (models with the touch head): mean error of the predicted touch offset in mm, over the
  frames that have one, in 3-D and in the horizontal plane (x, y: where the box is), next to the best
  constant (these frames' mean offset).
* hindsight hole (models with the hole head): the same figures for the hole offset (``hole_*``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch


def _f1(pred: np.ndarray, label: np.ndarray) -> float:
    tp = float(np.sum(pred & label))
    fp = float(np.sum(pred & ~label))
    fn = float(np.sum(~pred & label))
    return 0.0 if tp == 0 else 2 * tp / (2 * tp + fp + fn)


def evaluate(model_dir: str | os.PathLike, dataset, *, batch_size: int = 64, progress: bool = True,
             cache_mb: float | None = None, max_frames: int | None = None) -> dict[str, Any]:
    """Evaluate the checkpoint in `model_dir` on `dataset` (a directory or NAME@VERSION); see the module doc."""
    from tqdm import tqdm

    from vtdata.loader import TrainingSamples

    from .losses import TOUCH_SCALE_M
    from .train import (_stats_tensors, check_dataset_for_model, default_cache_mb, load_checkpoint,
                        prepare_batch, resize_batch, resolve_dataset)

    model, meta = load_checkpoint(model_dir)
    config = model.config
    check_dataset_for_model(dataset, config)
    path, immutable_id = resolve_dataset(dataset)
    trained_on = meta["dataset"]["immutable_id"]
    if immutable_id == trained_on:
        episodes = [int(e) for e in meta["split"]["val"]]
        which = "validation episodes of the training dataset"
        if not episodes:
            raise ValueError(f"{model_dir} was trained on all of {path} (no validation split): evaluate it on "
                             f"another dataset")
    else:
        episodes = None
        which = "all episodes (not the model's training dataset)"
    samples = TrainingSamples(path, episodes=episodes, cache_mb=cache_mb or default_cache_mb())
    stats = _stats_tensors(meta["normalization"])
    model = model.to(memory_format=torch.channels_last)
    n = len(samples) if max_frames is None else min(len(samples), int(max_frames))
    ee_mean = stats["proprio"][0][:3]
    ee_std = stats["proprio"][1][:3]

    epe_sum = zero_sum = pixels = 0.0
    contact_pred, contact_true = [], []
    aligned_ok = misaligned_ok = misaligned_rows = 0
    ee_err, ee_still = [], []
    touch_pred, touch_true = [], []
    hole_pred, hole_true = [], []
    bar = tqdm(total=n, desc="eval-repr", unit="frame", file=sys.stderr, disable=not progress, leave=False)
    with torch.no_grad():
        for lo in range(0, n, batch_size):
            raw = torch.utils.data.default_collate([samples[i] for i in range(lo, min(n, lo + batch_size))])
            out = model(prepare_batch(raw, stats, config))
            target = resize_batch(raw, config.image_size)
            if config.has_flow:
                mask = target["flow_mask"][:, 0] > 0.5
                epe = torch.linalg.vector_norm(out["flow"].float() - target["flow"], dim=1)
                epe_sum += float(epe[mask].sum())
                zero_sum += float(torch.linalg.vector_norm(target["flow"], dim=1)[mask].sum())
                pixels += float(mask.sum())
            contact_pred.append((out["contact_logit"] > 0).numpy())
            contact_true.append((raw["contact_next"] > 0.5).numpy())
            if config.has_alignment:
                aligned_ok += int((out["align_logit"] > 0).sum())
                has = raw["has_partner"] > 0.5
                misaligned_rows += int(has.sum())
                misaligned_ok += int(((out["align_logit_misaligned"] <= 0) & has).sum())
            ee_pred = out["ee_next"] * ee_std + ee_mean
            ee_err.append(torch.linalg.vector_norm(ee_pred - raw["ee_next"], dim=1).numpy() * 1000)
            ee_still.append(torch.linalg.vector_norm(raw["proprio"][:, :3] - raw["ee_next"], dim=1).numpy() * 1000)
            if config.has_touch:
                has = raw["has_touch"] > 0.5
                touch_pred.append((out["touch_offset"][has] * TOUCH_SCALE_M).numpy())
                touch_true.append(raw["touch_offset"][has].numpy())
            if config.has_hole:
                has = raw["has_hole"] > 0.5
                hole_pred.append((out["hole_offset"][has] * TOUCH_SCALE_M).numpy())
                hole_true.append(raw["hole_offset"][has].numpy())
            bar.update(raw["contact_next"].shape[0])
    bar.close()

    pred = np.concatenate(contact_pred)
    true = np.concatenate(contact_true)
    positive = float(true.mean())
    majority = positive >= 0.5
    from vtdata.provenance import code_version, portable_path, portable_reference

    result: dict[str, Any] = {  # paths as any machine reads them (vtdata.provenance), the weights by hash
        "model": portable_path(model_dir),
        "model_weights_sha256": (meta.get("files") or {}).get("model.safetensors"),
        "dataset": portable_reference(dataset),
        "dataset_path": portable_path(path),
        "code_version": code_version(),
        "immutable_id": immutable_id,
        "trained_on": trained_on,
        "frames": int(n),
        "episodes": which,
        "modalities": list(config.modalities),
        "fusion": config.fusion,
        "contact_accuracy": float((pred == true).mean()),
        "contact_f1": _f1(pred, true),
        "contact_positive_rate": positive,
        "contact_majority_accuracy": max(positive, 1 - positive),
        "contact_majority_f1": _f1(np.full_like(true, majority), true),
        "ee_error_mm": float(np.concatenate(ee_err).mean()),
        "ee_no_motion_error_mm": float(np.concatenate(ee_still).mean()),
    }
    if config.has_flow:
        epe = epe_sum / max(pixels, 1.0)
        zero = zero_sum / max(pixels, 1.0)
        result.update(flow_epe_px=epe, flow_zero_epe_px=zero, flow_epe_ratio=epe / zero if zero > 0 else None,
                      flow_valid_pixels=int(pixels))
    for name, on, preds, trues in (("touch", config.has_touch, touch_pred, touch_true),
                                   ("hole", config.has_hole, hole_pred, hole_true)):
        if not on:
            continue
        p = np.concatenate(preds) if preds else np.zeros((0, 3))
        t = np.concatenate(trues) if trues else np.zeros((0, 3))
        result[f"{name}_frames"] = int(len(t))
        if len(t):
            def mm(d: np.ndarray) -> float:
                return float(np.linalg.norm(d, axis=1).mean() * 1e3)

            const = t.mean(axis=0)
            result.update({f"{name}_error_mm": mm(p - t), f"{name}_mean_baseline_mm": mm(const - t),
                           f"{name}_xy_error_mm": mm((p - t)[:, :2]),
                           f"{name}_xy_mean_baseline_mm": mm((const - t)[:, :2])})
    if config.has_alignment:
        result.update(align_accuracy_aligned=aligned_ok / n,
                      align_accuracy_misaligned=misaligned_ok / max(misaligned_rows, 1),
                      align_accuracy=(aligned_ok + misaligned_ok) / (n + misaligned_rows),
                      misaligned_pairs=int(misaligned_rows))
    return result


def write_eval(model_dir: str | os.PathLike, result: dict) -> Path:
    """Store `result` as eval.json next to the checkpoint (atomically) and refresh the model card."""
    import json

    from .train import _atomic_write, _write_card

    out = Path(model_dir) / "eval.json"
    _atomic_write(out, (json.dumps(result, indent=2) + "\n").encode("utf-8"))
    _write_card(Path(model_dir))
    return out
