"""Self-supervised prediction heads.

* :class:`ActionConditionedFeature` - concat(z, action code) -> 128 -> z_dim (LeakyReLU), as released.
* :class:`OpticalFlowDecoder` - FlowNet-style decoder with skip connections to the image encoder's
  conv2..conv6 features; predicts flow (2 x h x w at conv2's resolution, 1/4 of the input) times
  sigmoid(mask) and the mask logit, both bilinearly upsampled to the input image size.
  Unlike the released decoder, every upsampling step lands on the resolution of the skip it is
  concatenated with: the released one up-sampled the 2 x 2 conv6 level twice before meeting conv5
  (4 x 4) and cropped the top-left quarter, misaligning the coarsest level. Parameter count is
  therefore 242,146 at z_dim = 128 (released: 307,682; the difference is the extra 64 -> 64 deconv).
* :class:`ContactHead` (Linear on the action-conditioned feature, logit of contact in the next step),
  :class:`AlignmentHead` (Linear on z, logit that the haptic and visual streams are aligned) and
  :class:`EndEffectorHead` (MLP z_dim-128-64-32-3 on the action-conditioned feature, next tip position).
  :class:`TouchHead` (MLP z_dim-128-64-3 on z, the hindsight touch offset; vt's addition, off by default).
  :class:`HoleHead` (the same MLP, the hindsight hole offset; vt's addition, off by default).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .encoders import IMAGE_CHANNELS, init_weights

LEAKY_SLOPE = 0.1


class ActionConditionedFeature(nn.Module):
    """concat(z, action code) -> Linear(z + a, 128) -> LeakyReLU -> Linear(128, z_dim) -> LeakyReLU."""

    def __init__(self, z_dim: int, action_code_dim: int = 32, hidden: int = 128):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(z_dim + action_code_dim, hidden),
            nn.LeakyReLU(LEAKY_SLOPE),
            nn.Linear(hidden, z_dim),
            nn.LeakyReLU(LEAKY_SLOPE),
        )

    def forward(self, z: torch.Tensor, action_code: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([z, action_code], dim=-1))


def _deconv(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.ConvTranspose2d(cin, cout, 4, 2, 1, bias=False), nn.LeakyReLU(LEAKY_SLOPE))


def _predict_flow(cin: int) -> nn.Conv2d:
    return nn.Conv2d(cin, 2, 3, 1, 1, bias=False)


def masked_flow_output(mask: nn.Module, x: torch.Tensor, flow: torch.Tensor, out_size) -> tuple[torch.Tensor, torch.Tensor]:
    """The flow decoders' last step (vt's and the reference's): the motion mask's logit from the last
    feature map, flow x sigmoid(mask), both upsampled bilinearly to the loss's resolution."""
    mask_logit = mask(x)
    flow = flow * torch.sigmoid(mask_logit)
    flow = F.interpolate(flow, size=out_size, mode="bilinear", align_corners=False)
    mask_logit = F.interpolate(mask_logit, size=out_size, mode="bilinear", align_corners=False)
    return flow, mask_logit


def _crop_to(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Crop a 2x-upsampled map to the skip's size (only differs by one pixel for odd sizes)."""
    h, w = ref.shape[-2:]
    if x.shape[-2] < h or x.shape[-1] < w:  # cannot happen for stride-2 'same' encoders; be safe
        return F.interpolate(x, size=(h, w), mode="bilinear", align_corners=False)
    return x[..., :h, :w]


class OpticalFlowDecoder(nn.Module):
    """Flow + mask decoder. ``forward(feature, skips, out_size) -> (flow, mask_logit)``.

    ``feature`` is the (B, z_dim) action-conditioned feature, tiled over conv6's map and concatenated
    with it; ``skips`` are the image encoder's (conv2, ..., conv6) maps; the outputs are
    (B, 2, H, W) flow in input pixels and (B, 1, H, W) mask logit at ``out_size`` = (H, W).
    """

    def __init__(self, z_dim: int, skip_channels: tuple[int, ...] = IMAGE_CHANNELS[1:],
                 width: int = 64, deconv_width: int = 32):
        super().__init__()
        if len(skip_channels) != 5:
            raise ValueError("OpticalFlowDecoder expects the 5 skip maps conv2..conv6")
        c2, c3, c4, c5, c6 = skip_channels
        self.in_conv = nn.Sequential(nn.Conv2d(c6 + z_dim, width, 1), nn.LeakyReLU(LEAKY_SLOPE))
        self.predict6 = _predict_flow(width)
        # coarse -> fine: upsample to the next skip's resolution, concat [skip, deconv, upsampled flow]
        cin = width
        self.deconvs = nn.ModuleList()
        self.upflows = nn.ModuleList()
        self.predicts = nn.ModuleList()
        for skip_c in (c5, c4, c3, c2):
            self.deconvs.append(_deconv(cin, deconv_width))
            self.upflows.append(nn.ConvTranspose2d(2, 2, 4, 2, 1, bias=False))
            cin = skip_c + deconv_width + 2
            self.predicts.append(_predict_flow(cin))
        self.mask = nn.Conv2d(cin, 1, 3, 1, 1, bias=False)
        init_weights(self)

    def forward(self, feature: torch.Tensor, skips: tuple[torch.Tensor, ...],
                out_size: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
        conv2, conv3, conv4, conv5, conv6 = skips
        tiled = feature[:, :, None, None].expand(-1, -1, *conv6.shape[-2:])
        x = self.in_conv(torch.cat([conv6, tiled], dim=1))
        flow = self.predict6(x)
        for deconv, upflow, predict, skip in zip(self.deconvs, self.upflows, self.predicts,
                                                 (conv5, conv4, conv3, conv2)):
            x = torch.cat([skip, _crop_to(deconv(x), skip), _crop_to(upflow(flow), skip)], dim=1)
            flow = predict(x)
        return masked_flow_output(self.mask, x, flow, out_size)


class ContactHead(nn.Module):
    """Linear(z_dim, 1) on the action-conditioned feature -> (B,) logit of contact in the next step."""

    def __init__(self, z_dim: int):
        super().__init__()
        self.fc = nn.Linear(z_dim, 1)

    def forward(self, feature: torch.Tensor) -> torch.Tensor:
        return self.fc(feature).squeeze(-1)


class AlignmentHead(nn.Module):
    """Linear(z_dim, 1) on z -> (B,) logit that the streams are time-aligned (1 = aligned)."""

    def __init__(self, z_dim: int):
        super().__init__()
        self.fc = nn.Linear(z_dim, 1)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.fc(z).squeeze(-1)


class EndEffectorHead(nn.Module):
    """MLP z_dim-128-64-32-3 on the action-conditioned feature -> next end-effector (tip) position."""

    def __init__(self, z_dim: int, out_dim: int = 3, hidden: tuple[int, ...] = (128, 64, 32)):
        super().__init__()
        layers = []
        cin = z_dim
        for cout in hidden:
            layers += [nn.Linear(cin, cout), nn.LeakyReLU(LEAKY_SLOPE)]
            cin = cout
        layers.append(nn.Linear(cin, out_dim))
        self.net = nn.Sequential(*layers)

    def forward(self, feature: torch.Tensor) -> torch.Tensor:
        return self.net(feature)


class TouchHead(EndEffectorHead):
    """MLP z_dim-128-64-3 on z itself (no action) -> the hindsight touch offset (where the tip will first be
    in contact, relative to now), in units of TOUCH_SCALE_M. On z rather than the action-conditioned feature:
    the point is that the representation carries where the box is."""

    def __init__(self, z_dim: int):
        super().__init__(z_dim, 3, hidden=(128, 64))


class HoleHead(EndEffectorHead):
    """MLP z_dim-128-64-3 on z -> the hindsight hole offset: where the robot's own insertion of this episode
    ended (the hole's bottom), relative to the tip now, in units of TOUCH_SCALE_M (vtdata.loader.hole_targets).
    On z, like TouchHead: what a policy on the frozen z needs is where the hole is relative to the peg."""

    def __init__(self, z_dim: int):
        super().__init__(z_dim, 3, hidden=(128, 64))
