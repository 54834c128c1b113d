"""Self-supervised losses: ``compute_losses(outputs, batch, config) -> dict`` of weighted terms + total.

Targets read from the batch:

* ``flow`` (B, 2, H, W) pixels and ``flow_mask`` (B, 1, H, W) in {0, 1} - only when ``config.has_flow``;
* ``contact_next`` (B,) in {0, 1};
* ``has_partner`` (B,) in {0, 1} - rows whose misaligned pair is real (needed only when the outputs
  carry ``align_logit_misaligned``);
* ``ee_next`` (B, 3) next end-effector position.

Terms (each already multiplied by its weight from the config):

* ``flow``: endpoint error ||flow_pred - flow||_2 averaged over pixels with flow_mask == 1
  (the released code averaged over all pixels); 0 when a batch has no valid pixel;
* ``flow_mask``: BCE of the mask logit against flow_mask, mean over all pixels;
* ``contact``: BCE of the contact logit;
* ``align``: BCE of the aligned pair's logit against 1 (all rows);
* ``misalign``: BCE of the misaligned pair's logit against 0, mean over rows with has_partner
  (0 when no row has a partner or the model produced no misaligned logit);
* ``ee``: MSE of the next end-effector position (mean over rows and the 3 axes);
* ``kl``: KL(N(mu, var) || N(0, I)) summed over z, mean over rows (PoE only).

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


def flow_endpoint_error(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean endpoint error over pixels where mask == 1 (0 if none). Finite gradient at zero error."""
    epe = torch.linalg.vector_norm(pred - target, dim=1, keepdim=True)  # (B, 1, H, W)
    mask = mask.to(epe.dtype)
    return (epe * mask).sum() / mask.sum().clamp_min(1.0)


def compute_losses(outputs: dict, batch: dict, config: ModelConfig) -> dict[str, torch.Tensor]:
    terms: dict[str, torch.Tensor] = {}
    if config.has_flow:
        flow_mask = _target(batch, "flow_mask").to(outputs["flow"].dtype)
        terms["flow"] = config.flow_weight * flow_endpoint_error(outputs["flow"], _target(batch, "flow"), flow_mask)
        terms["flow_mask"] = config.flow_mask_weight * F.binary_cross_entropy_with_logits(
            outputs["flow_mask_logit"], flow_mask
        )
    contact_logit = outputs["contact_logit"]
    terms["contact"] = config.contact_weight * F.binary_cross_entropy_with_logits(
        contact_logit, _target(batch, "contact_next").to(contact_logit.dtype).reshape(contact_logit.shape)
    )
    if config.has_alignment:
        align = outputs["align_logit"]
        terms["align"] = config.align_weight * F.binary_cross_entropy_with_logits(align, torch.ones_like(align))
        mis = outputs.get("align_logit_misaligned")
        if mis is not None:
            rows = _target(batch, "has_partner").to(mis.dtype).reshape(mis.shape)
            bce = F.binary_cross_entropy_with_logits(mis, torch.zeros_like(mis), reduction="none")
            terms["misalign"] = config.misalign_weight * (bce * rows).sum() / rows.sum().clamp_min(1.0)
        else:
            terms["misalign"] = align.new_zeros(())
    ee = outputs["ee_next"]
    terms["ee"] = config.ee_weight * F.mse_loss(ee, _target(batch, "ee_next").to(ee.dtype))
    if config.fusion == "poe":
        terms["kl"] = config.kl_weight * kl_to_standard_normal(outputs["mu"], outputs["var"]).mean()
    terms["total"] = torch.stack(list(terms.values())).sum()
    return terms
