"""Self-supervised losses: ``compute_losses(outputs, batch, config) -> dict`` of weighted terms + total.

Targets read from the batch:

* ``flow`` (B, 2, H, W) pixels and ``flow_mask`` (B, 1, H, W) in {0, 1} - only when ``config.has_flow``;
* ``contact_next`` (B,) in {0, 1};
* ``has_partner`` (B,) in {0, 1} - rows whose misaligned pair is real (needed only when the outputs
  carry ``align_logit_misaligned``);
* ``ee_next`` (B, 3) next end-effector position;
* ``touch_offset`` (B, 3) m and ``has_touch`` (B,) in {0, 1} - only when ``config.has_touch``;
* ``hole_offset`` (B, 3) m and ``has_hole`` (B,) in {0, 1} - only when ``config.has_hole``.

Terms (each already multiplied by its weight from the config):

* ``flow``: endpoint error ||flow_pred - flow||_2 averaged over pixels with flow_mask == 1
  (the released code averaged over all pixels); 0 when a batch has no valid pixel;
* ``flow_mask``: BCE of the mask logit against the *motion* mask - valid (flow_mask == 1) and moving
  (|flow| > MOTION_PX) - mean over all pixels. The decoder multiplies its flow by sigmoid(mask), so a
  mask that learns where the scene moves zeroes the static background exactly; trained against the
  validity mask instead (nearly every pixel is valid) the gate stays open and static pixels get noise;
* ``contact``: BCE of the contact logit;
* ``align``: BCE of the aligned pair's logit against 1 (all rows);
* ``misalign``: BCE of the misaligned pair's logit against 0, mean over rows with has_partner
  (0 when no row has a partner or the model produced no misaligned logit);
* ``ee``: MSE of the next end-effector position (mean over rows and the 3 axes; the trainer feeds it
  normalized with the proprioception statistics of x, y, z);
* ``kl``: KL(N(mu, var) || N(0, I)) summed over z, mean over rows (PoE only);
* ``touch``: MSE of the hindsight touch offset in units of TOUCH_SCALE_M (mean over the 3 axes and the
  rows with has_touch; 0 when none has) - only when ``config.has_touch``;
* ``hole``: the same for the hindsight hole offset over the rows with has_hole - only when ``config.has_hole``.

Terms whose head does not exist for the configuration (flow without rgb, alignment without both a
vision and a haptic modality, KL for concat fusion) are absent from the dict.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from .fusion import kl_to_standard_normal
from .model import ModelConfig


def _target(batch: dict, key: str) -> torch.Tensor:
    if key not in batch:
        raise KeyError(f"batch lacks the target {key!r}")
    return batch[key]


def flow_length(flow: torch.Tensor) -> torch.Tensor:
    """(B, 1, H, W) length of a (B, 2, H, W) flow, sqrt(u^2 + v^2), with the gradient 0 where the length is 0
    (as torch.linalg.vector_norm's). Written out because vector_norm over dim 1 of an NCHW tensor takes a
    slow strided reduction on the CPU: 194 ms forward for 64 x 2 x 128 x 128 against 0.9 ms here, and 12-20 %
    of a training step at 128 px (vt bench train; profiled). Exactly 0 at 0 (the inner where keeps sqrt's
    infinite slope at 0 out of the gradient)."""
    if flow.shape[1] != 2:
        raise ValueError(f"flow must have 2 channels (u, v), got shape {tuple(flow.shape)}")
    u, v = flow[:, 0:1], flow[:, 1:2]
    sq = u * u + v * v
    moving = sq > 0
    return torch.where(moving, torch.where(moving, sq, torch.ones_like(sq)).sqrt(), torch.zeros_like(sq))


def flow_endpoint_error(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean endpoint error over pixels where mask == 1 (0 if none). Finite gradient at zero error."""
    epe = flow_length(pred - target)  # (B, 1, H, W)
    mask = mask.to(epe.dtype)
    return (epe * mask).sum() / mask.sum().clamp_min(1.0)


DENOMINATORS = ("rows", "flow_pixels", "pixels", "partner_rows", "touch_rows", "hole_rows")
TOUCH_SCALE_M = 0.05  # the touch offset is learned in units of 5 cm (offsets span about +-0.2 m)
MOTION_PX = 1e-3  # a valid pixel whose flow is longer than this (pixels) moves


def motion_mask(flow: torch.Tensor, flow_mask: torch.Tensor) -> torch.Tensor:
    """(B, 1, H, W) 1.0 where the flow is valid and longer than MOTION_PX, else 0.0."""
    moving = flow_length(flow) > MOTION_PX
    return (moving & (flow_mask > 0.5)).to(flow.dtype)


def loss_denominators(batch: dict, config: ModelConfig) -> dict[str, torch.Tensor]:
    """What each loss term is averaged over, counted in this batch (float64 scalars).

    rows: samples; flow_pixels: pixels with flow_mask == 1; pixels: all mask pixels; partner_rows: rows
    whose misaligned pair is real. Data-parallel training all-reduces (sums) these over the ranks' shards
    and passes them to :func:`compute_losses`, so every rank's terms are its share of the *global* batch
    mean and the summed gradients equal those of one process on the whole batch.
    """
    rows = _target(batch, "contact_next").shape[0]
    out = {"rows": torch.tensor(float(rows), dtype=torch.float64)}
    if config.has_flow:
        mask = _target(batch, "flow_mask")
        out["flow_pixels"] = mask.sum(dtype=torch.float64)
        out["pixels"] = torch.tensor(float(mask.numel()), dtype=torch.float64)
    if config.has_alignment and "has_partner" in batch:
        out["partner_rows"] = batch["has_partner"].sum(dtype=torch.float64)
    if config.has_touch:
        out["touch_rows"] = _target(batch, "has_touch").sum(dtype=torch.float64)
    if config.has_hole:
        out["hole_rows"] = _target(batch, "has_hole").sum(dtype=torch.float64)
    return out


def compute_losses(outputs: dict, batch: dict, config: ModelConfig,
                   denominators: dict[str, torch.Tensor] | None = None) -> dict[str, torch.Tensor]:
    """Weighted loss terms and their sum ``total`` (see the module docstring).

    ``denominators`` (from :func:`loss_denominators`, possibly summed over data-parallel ranks) replace the
    batch's own counts; each term is then sum over this batch / denominator. Without it the terms are
    plain batch means.
    """
    counts = loss_denominators(batch, config)
    if denominators is not None:
        counts.update(denominators)
    dtype = outputs["contact_logit"].dtype

    def per(key: str) -> torch.Tensor:
        return counts[key].to(dtype).clamp_min(1.0)

    terms: dict[str, torch.Tensor] = {}
    if config.has_flow:
        flow_mask = _target(batch, "flow_mask").to(outputs["flow"].dtype)
        epe = flow_length(outputs["flow"] - _target(batch, "flow"))
        terms["flow"] = config.flow_weight * (epe * flow_mask).sum() / per("flow_pixels")
        terms["flow_mask"] = config.flow_mask_weight * F.binary_cross_entropy_with_logits(
            outputs["flow_mask_logit"], motion_mask(_target(batch, "flow"), flow_mask).to(flow_mask.dtype),
            reduction="sum") / per("pixels")
    contact_logit = outputs["contact_logit"]
    terms["contact"] = config.contact_weight * F.binary_cross_entropy_with_logits(
        contact_logit, _target(batch, "contact_next").to(dtype).reshape(contact_logit.shape), reduction="sum"
    ) / per("rows")
    if config.has_alignment:
        align = outputs["align_logit"]
        terms["align"] = config.align_weight * F.binary_cross_entropy_with_logits(
            align, torch.ones_like(align), reduction="sum") / per("rows")
        mis = outputs.get("align_logit_misaligned")
        if mis is not None:
            rows = _target(batch, "has_partner").to(mis.dtype).reshape(mis.shape)
            bce = F.binary_cross_entropy_with_logits(mis, torch.zeros_like(mis), reduction="none")
            terms["misalign"] = config.misalign_weight * (bce * rows).sum() / per("partner_rows")
        else:
            terms["misalign"] = align.new_zeros(())
    ee = outputs["ee_next"]
    terms["ee"] = config.ee_weight * F.mse_loss(ee, _target(batch, "ee_next").to(ee.dtype), reduction="sum") \
        / (per("rows") * ee.shape[-1])
    if config.has_touch:
        pred = outputs["touch_offset"]
        rows = _target(batch, "has_touch").to(pred.dtype).reshape(-1, 1)
        target = _target(batch, "touch_offset").to(pred.dtype) / TOUCH_SCALE_M
        terms["touch"] = config.touch_weight * (((pred - target) ** 2) * rows).sum() / (per("touch_rows") * 3)
    if config.has_hole:
        pred = outputs["hole_offset"]
        rows = _target(batch, "has_hole").to(pred.dtype).reshape(-1, 1)
        target = _target(batch, "hole_offset").to(pred.dtype) / TOUCH_SCALE_M
        terms["hole"] = config.hole_weight * (((pred - target) ** 2) * rows).sum() / (per("hole_rows") * 3)
    if config.fusion == "poe":
        terms["kl"] = config.kl_weight * kl_to_standard_normal(outputs["mu"], outputs["var"]).sum() / per("rows")
    terms["total"] = torch.stack(list(terms.values())).sum()
    return terms
