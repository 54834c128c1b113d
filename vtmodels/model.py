"""The multimodal self-supervised model: config, encoders, fusion and heads put together.

Batch convention (dict of tensors):

===================  ===================  =====================================================
key                  shape                meaning
===================  ===================  =====================================================
``rgb``              (B, 3, H, W)         image in [0, 1] (H = W = ``config.image_size``)
``depth``            (B, 1, H, W)         depth in metres
``ft``               (B, 32, 6)           last 32 F/T samples (normalized)
``proprio``          (B, 13)              proprioception (normalized)
``action``           (B, 3)               end-effector displacement (normalized); forward only
``ft_partner``       (B, 32, 6)           optional: F/T from another segment (misaligned pair)
``proprio_partner``  (B, 13)              optional: proprio from the same other sample
``tactile``          (B, 2, 3, R, C)      tactile pads (N; the encoder squashes them), with "tactile" on
``tactile_partner``  (B, 2, 3, R, C)      optional: tactile from the same other sample
``z_noise``          (B, z_dim)           optional: N(0, I) draw for the PoE sample (training)
``z_noise_partner``  (B, z_dim)           optional: the same for the misaligned pair's sample
===================  ===================  =====================================================

Only the keys of the configured modalities are read. Switching a modality off removes its encoder
(and so its parameters and its PoE expert) from the model - it is not zeroed input.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from .encoders import ActionEncoder, DepthEncoder, ForceTorqueEncoder, ImageEncoder, ProprioEncoder, TactileEncoder
from .fusion import ConcatFusion, PoEFusion
from .heads import (
    ActionConditionedFeature,
    AlignmentHead,
    ContactHead,
    EndEffectorHead,
    HoleHead,
    OpticalFlowDecoder,
    TouchHead,
)

from .names import DEFAULT_MODALITIES, FUSIONS, HAPTIC, HOLE_FRAMES, MODALITIES, VISION  # noqa: F401  (re-exported)


@dataclass(frozen=True)
class ModelConfig:
    """Model and loss configuration, validated on construction.

    ``modalities`` is any non-empty subset of ("rgb", "depth", "ft", "proprio", "tactile") (default: the
    first four, the paper's); it is stored in that canonical order. "tactile" is haptic: it goes with F/T
    and proprioception in the misaligned pair. ``fusion`` is "poe" (Product of Experts with an N(0, I)
    prior; the default) or "concat" (deterministic).

    Which heads and loss terms exist depends on the modalities:

    * Optical flow (and its mask) is predicted from the RGB encoder's skip features, so it needs
      "rgb": **without rgb the flow decoder is not built, there are no ``flow`` /
      ``flow_mask_logit`` outputs, and the ``flow`` and ``flow_mask`` loss terms are removed**
      (``has_flow`` is False).
    * Alignment (are the haptic streams from the same time as the images?) needs at least one vision
      and at least one haptic modality: with vision only the misaligned pair is identical to the
      aligned one, and with haptics only the partner's F/T and proprio come from one real sample, so
      the task is ill-posed. Without both sides the alignment head and the ``align`` / ``misalign``
      loss terms are removed (``has_alignment`` is False).
    * The KL term exists for the PoE fusion only.

    Loss weights (paper / released defaults): flow endpoint error (mean over valid pixels) 10,
    flow-mask BCE 1, contact BCE 1, alignment BCE 0.5 (aligned) + 0.5 (misaligned), end-effector
    MSE 1, KL 0.05. ``touch_weight`` (default 0: off, the paper's objectives) adds vt's hindsight touch
    target: a head on z predicts where the tip will first be in contact relative to now
    (vtdata.loader.touch_targets; MSE in units of 5 cm over the frames that have one). The ablation found
    that z trained on the paper's objectives does not say where the hole is (results/ablation), and a
    policy cannot find the hole without it. ``hole_weight`` (default 0: off) adds vt's hindsight hole
    target: a head on z predicts where the robot's own insertion of the episode ended - the hole's bottom -
    relative to the tip now (vtdata.loader.hole_targets, from the tip's positions, the F/T contact label
    and the fixture's height; MSE in units of 5 cm over the frames of episodes that completed).
    ``image_keypoints`` (default 0: the paper's image encoder) gives the RGB and depth encoders K
    spatial-softmax keypoints each (vtmodels.encoders.SpatialSoftmax): the expected image coordinates of K
    learned feature maps at 1/4 of the input resolution, appended to the pooled features before the output
    layer, so that where things are in the image reaches z explicitly (at 64 px the paper's encoder pools
    a 1 x 1 map). ``coord_channels`` (default false) adds two input channels holding each pixel's column
    and row in [-1, 1] to the RGB and depth encoders (CoordConv). ``hole_frame`` (with the hole head):
    "tip" (default) - the head on z predicts the offset from the tip to the hole; "world" - it predicts
    where the hole is in the world (the robot's base frame, about HOLE_WORLD_ORIGIN), and the model's
    hole offset is that minus the tip's position from the proprioception (the robot's own kinematics,
    exact). The camera is fixed in the world, so the images say where the box is directly; the offset
    from a moving tip must also subtract the tip, and a supervised locator from the same images does
    that 2.4x worse (results/insertion/vision_precision.py: 12.1 mm against 5.0). Same target and loss.
    """

    modalities: tuple[str, ...] = DEFAULT_MODALITIES
    fusion: str = "poe"
    z_dim: int = 128
    image_size: int = 128
    proprio_dim: int = 13
    action_dim: int = 3
    ee_dim: int = 3
    flow_weight: float = 10.0
    flow_mask_weight: float = 1.0
    contact_weight: float = 1.0
    align_weight: float = 0.5
    misalign_weight: float = 0.5
    ee_weight: float = 1.0
    kl_weight: float = 0.05
    touch_weight: float = 0.0
    hole_weight: float = 0.0
    image_keypoints: int = 0
    coord_channels: bool = False
    hole_frame: str = "tip"

    def __post_init__(self):
        mods = self.modalities
        if isinstance(mods, str):
            mods = (mods,)
        mods = tuple(mods)
        unknown = [m for m in mods if m not in MODALITIES]
        if unknown:
            raise ValueError(f"unknown modality {unknown!r}; allowed modalities are {MODALITIES}")
        if len(set(mods)) != len(mods):
            raise ValueError(f"duplicate modality in {mods!r}")
        if not mods:
            raise ValueError(f"at least one modality is required; allowed modalities are {MODALITIES}")
        object.__setattr__(self, "modalities", tuple(m for m in MODALITIES if m in mods))
        if self.fusion not in FUSIONS:
            raise ValueError(f"unknown fusion {self.fusion!r}; allowed fusions are {FUSIONS}")
        for name in ("z_dim", "image_size", "proprio_dim", "action_dim", "ee_dim"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if self.image_size < 16:
            raise ValueError(f"image_size must be at least 16, got {self.image_size}")
        for name in ("flow_weight", "flow_mask_weight", "contact_weight", "align_weight",
                     "misalign_weight", "ee_weight", "kl_weight", "touch_weight", "hole_weight"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        k = self.image_keypoints
        if not isinstance(k, int) or isinstance(k, bool) or not 0 <= k <= 256:
            raise ValueError(f"image_keypoints must be a whole number in [0, 256] (0: the paper's image encoder), "
                             f"got {k!r}")
        if not isinstance(self.coord_channels, bool):
            raise ValueError(f"coord_channels must be true or false, got {self.coord_channels!r}")
        if self.hole_frame not in HOLE_FRAMES:
            raise ValueError(f"hole_frame must be one of {', '.join(HOLE_FRAMES)}, got {self.hole_frame!r}")
        if self.hole_frame != "tip" and not self.has_hole:
            raise ValueError(f"hole_frame {self.hole_frame!r} is the hole head's frame (--hole-frame): it needs the "
                             f"hole head, hole_weight > 0 (--hole-weight W)")

    @property
    def has_flow(self) -> bool:
        """Flow head and losses exist only when rgb is on."""
        return "rgb" in self.modalities

    @property
    def has_alignment(self) -> bool:
        """Alignment head and losses exist only with a vision and a haptic modality."""
        return any(m in self.modalities for m in VISION) and any(m in self.modalities for m in HAPTIC)

    @property
    def has_touch(self) -> bool:
        """The hindsight touch head and loss (vt's addition to the paper's objectives) exist when weighted."""
        return self.touch_weight > 0

    @property
    def has_hole(self) -> bool:
        """The hindsight hole head and loss (vt's addition to the paper's objectives) exist when weighted."""
        return self.hole_weight > 0

    @property
    def haptic_modalities(self) -> tuple[str, ...]:
        return tuple(m for m in self.modalities if m in HAPTIC)


# hole_frame "world": the head predicts the hole's bottom relative to this point (m, the robot's base frame: the
# centre of the cell's box range at the hole floor's height), in units of TOUCH_SCALE_M. Frozen: it is part of
# every world-frame checkpoint's meaning (and not stored in them), so it must not follow the cell's defaults.
HOLE_WORLD_ORIGIN = (0.56, 0.0, 0.01)


def _build_encoder(name: str, config: ModelConfig) -> nn.Module:
    if name == "rgb":
        return ImageEncoder(config.z_dim, keypoints=config.image_keypoints, coords=config.coord_channels)
    if name == "depth":
        return DepthEncoder(config.z_dim, keypoints=config.image_keypoints, coords=config.coord_channels)
    if name == "ft":
        return ForceTorqueEncoder(config.z_dim)
    if name == "proprio":
        return ProprioEncoder(config.z_dim, config.proprio_dim)
    if name == "tactile":
        return TactileEncoder(config.z_dim)
    raise ValueError(name)


class MultimodalModel(nn.Module):
    """Encoders of the configured modalities, fusion, and the self-supervised heads.

    Attributes: ``encoders`` (ModuleDict keyed by modality), ``fusion``, ``action_encoder``,
    ``action_feature``, ``flow_decoder`` (None without rgb), ``contact_head``, ``align_head``
    (None without alignment), ``ee_head``.

    ``encode(batch)`` gives the representation z only (no action needed); ``forward(batch)`` runs all
    heads. PoE z is sampled in training mode and is the mean in eval mode.
    """

    def __init__(self, config: ModelConfig | None = None):
        super().__init__()
        self.config = config = config or ModelConfig()
        self.encoders = nn.ModuleDict({m: _build_encoder(m, config) for m in config.modalities})
        if config.fusion == "poe":
            self.fusion = PoEFusion(config.z_dim)
        else:
            self.fusion = ConcatFusion(len(config.modalities), config.z_dim)
        self.action_encoder = ActionEncoder(config.action_dim)
        self.action_feature = ActionConditionedFeature(config.z_dim, self.action_encoder.out_dim)
        self.flow_decoder = (
            OpticalFlowDecoder(config.z_dim, self.encoders["rgb"].skip_channels) if config.has_flow else None
        )
        self.contact_head = ContactHead(config.z_dim)
        self.align_head = AlignmentHead(config.z_dim) if config.has_alignment else None
        self.ee_head = EndEffectorHead(config.z_dim, config.ee_dim)
        self.touch_head = TouchHead(config.z_dim) if config.has_touch else None
        self.hole_head = HoleHead(config.z_dim) if config.has_hole else None

    # ------------------------------------------------------------------ parameter groups
    def representation_modules(self) -> list[nn.Module]:
        """Modules that produce z (modality encoders + fusion): what a frozen-encoder policy keeps."""
        return [self.encoders, self.fusion]

    def representation_parameters(self) -> list[nn.Parameter]:
        return [p for m in self.representation_modules() for p in m.parameters()]

    def freeze_representation(self, frozen: bool = True) -> None:
        """Set requires_grad = not frozen on the encoders and fusion."""
        for p in self.representation_parameters():
            p.requires_grad_(not frozen)

    def encoder_parameter_counts(self) -> dict[str, int]:
        return {m: sum(p.numel() for p in enc.parameters()) for m, enc in self.encoders.items()}

    # ------------------------------------------------------------------ encoding
    def _check_inputs(self, batch: dict, keys: tuple[str, ...]) -> int:
        missing = [k for k in keys if k not in batch]
        if missing:
            raise KeyError(f"batch lacks {missing} (model modalities {self.config.modalities})")
        size = self.config.image_size
        batch_size = None
        for k in keys:
            x = batch[k]
            if k in VISION:
                channels = 3 if k == "rgb" else 1
                if x.dim() != 4 or x.shape[1] != channels or tuple(x.shape[-2:]) != (size, size):
                    raise ValueError(f"{k} must be (B, {channels}, {size}, {size}), got {tuple(x.shape)}")
            if batch_size is None:
                batch_size = x.shape[0]
            elif x.shape[0] != batch_size:
                raise ValueError(f"batch size mismatch: {k} has {x.shape[0]} rows, expected {batch_size}")
        return batch_size

    def _modality_codes(self, batch: dict, names: tuple[str, ...]) -> tuple[dict, tuple | None]:
        codes, skips = {}, None
        for m in names:
            if m in VISION:
                codes[m], feats = self.encoders[m](batch[m])
                if m == "rgb":
                    skips = feats
            else:
                codes[m] = self.encoders[m](batch[m])
        return codes, skips

    def _fuse(self, codes: dict, sample: bool | None, noise: torch.Tensor | None = None) -> dict:
        return self.fusion([codes[m] for m in self.config.modalities], sample=sample, noise=noise)

    def encode_distribution(self, batch: dict, sample: bool | None = None) -> dict[str, torch.Tensor]:
        """z (and mu, var for PoE) from the configured modalities; ``sample`` None = sample iff training."""
        self._check_inputs(batch, self.config.modalities)
        codes, _ = self._modality_codes(batch, self.config.modalities)
        return self._fuse(codes, sample)

    def hole_offset(self, z: torch.Tensor, tip: torch.Tensor | None = None) -> torch.Tensor:
        """The hole head's estimate (B, 3) of where the hole's bottom is relative to the tip, in units of
        TOUCH_SCALE_M. hole_frame "world": the head's world position minus the tip (`tip`: (B, 3) or the
        proprioception (B, 13), whose first 3 are the tip's position, m, raw: not the normalized proprio the
        encoders see; forward takes it from ``batch["tip"]``)."""
        if self.hole_head is None:
            raise ValueError("this model has no hole head (hole_weight 0): train one with vt train-repr "
                             "--hole-weight W, or leave the hole estimate (--with-hole-estimate) off")
        out = self.hole_head(z)
        if self.config.hole_frame == "world":
            if tip is None:
                raise ValueError("a world-frame hole head (hole_frame 'world') needs the tip's position: pass the raw "
                                 "proprioception (forward: batch['tip'], which vtmodels.train.normalize_batch adds)")
            from .losses import TOUCH_SCALE_M

            origin = torch.as_tensor(HOLE_WORLD_ORIGIN, dtype=out.dtype, device=out.device)
            out = out - (tip[:, :3].to(device=out.device, dtype=out.dtype) - origin) / TOUCH_SCALE_M
        return out

    def encode(self, batch: dict, sample: bool | None = None) -> torch.Tensor:
        """The representation z (B, z_dim); no action needed."""
        return self.encode_distribution(batch, sample)["z"]

    # ------------------------------------------------------------------ full forward
    def forward(self, batch: dict) -> dict[str, torch.Tensor]:
        """All self-supervised outputs.

        Returns ``z``, ``mu`` / ``var`` (PoE only), ``action_feature``, ``contact_logit`` (B,),
        ``ee_next`` (B, 3), and when the heads exist ``flow`` (B, 2, H, W), ``flow_mask_logit``
        (B, 1, H, W), ``align_logit`` (B,). When the batch has the partner haptic streams
        (``ft_partner`` / ``proprio_partner`` for the configured haptic modalities) the
        misaligned pair - this frame's images with the partner's haptics - is encoded too and
        ``align_logit_misaligned`` (B,) is returned (vision codes are reused, not recomputed).
        """
        cfg = self.config
        self._check_inputs(batch, cfg.modalities + ("action",))
        codes, skips = self._modality_codes(batch, cfg.modalities)
        fused = self._fuse(codes, None, batch.get("z_noise"))
        z = fused["z"]
        out = dict(fused)
        feature = self.action_feature(z, self.action_encoder(batch["action"]))
        out["action_feature"] = feature
        out["contact_logit"] = self.contact_head(feature)
        out["ee_next"] = self.ee_head(feature)
        if self.touch_head is not None:
            out["touch_offset"] = self.touch_head(z)
        if self.hole_head is not None:
            out["hole_offset"] = self.hole_offset(z, batch.get("tip"))  # the raw tip (normalize_batch keeps it)
        if self.flow_decoder is not None:
            out["flow"], out["flow_mask_logit"] = self.flow_decoder(feature, skips, tuple(batch["rgb"].shape[-2:]))
        if self.align_head is not None:
            out["align_logit"] = self.align_head(z)
            partner_keys = tuple(f"{m}_partner" for m in cfg.haptic_modalities)
            present = [k for k in partner_keys if k in batch]
            if present:
                if len(present) != len(partner_keys):
                    raise KeyError(f"misaligned pair needs all of {partner_keys}, got only {present}")
                partner = {m: batch[f"{m}_partner"] for m in cfg.haptic_modalities}
                self._check_inputs({**partner, "ref": z}, cfg.haptic_modalities + ("ref",))
                partner_codes, _ = self._modality_codes(partner, cfg.haptic_modalities)
                mixed = {**codes, **partner_codes}
                mixed_z = self._fuse(mixed, None, batch.get("z_noise_partner"))["z"]
                out["align_logit_misaligned"] = self.align_head(mixed_z)
        return out
