"""A reference model built layer for layer like the authors' released one, timed by `vt bench train`.

Built from the table "Architecture in the released code" and the list "Losses and training in the released
code" in ../shared/reference/paper.md (the released code itself is not copied). It exists to give vt's model
a measured yardstick: the same work as the released model (the same layers, widths, kernels, losses and
optimizer), written the way a plain port runs it (NCHW, eager, PyTorch's default layout). It is not used
for training representations; its deliberate defects are the released code's, not vt's.

Layers (z_dim 128; every encoder outputs 2 x z_dim = 256, mean and variance parameter; LeakyReLU(0.1)
after every conv and linear layer, including the encoders' last one, as vtmodels/encoders.py records of
the released code):

=====================  ==========================================================================  =========
part                   layers                                                                      params
=====================  ==========================================================================  =========
image encoder          6 Conv2d stride 2, 3-16-32-64-64-128-128, kernels 7,5,5,3,3,3; Linear 512-256   456,160
depth encoder          6 Conv2d stride 2, 1-32-64-64-64-128-128, kernels 3,3,4,3,3,3; Linear 512-256   474,112
F/T encoder            tanh, then 5 causal Conv1d k=2 s=2, 6-16-32-64-128-256 over 32 samples           87,728
proprio encoder        MLP 8-32-64-128-256                                                           43,744
action encoder         MLP 4-32-32                                                                    1,216
fusion                 PoE of the 4 experts and a fixed N(0, I) prior; var = softplus + 1e-8; z drawn    256
action-cond. feature   concat(z, action code) 160-128-128                                            37,120
flow decoder           FlowNet-style, skips to image conv2..conv6, flow 2 x S/4 x S/4 x sigmoid(mask) 307,682
contact head           Linear 128-1 on the action-conditioned feature                                   129
pairing head           Linear 128-1 on z                                                                129
end-effector head      MLP 128-128-64-32-4 on the action-conditioned feature                          26,980
total                                                                                                1,435,256
=====================  ==========================================================================  =========

Every count the table states is matched exactly. Two of them needed a choice the table leaves open:

* The total (1,435,256) is 256 more than the sum of the layers above without the fusion row: the PoE
  prior's mean and variance (2 x 128) are held as parameters that are never trained (requires_grad
  False), which is what makes the table's total come out exactly. Trainable: 1,435,000.
* The flow decoder's 307,682 is the plain FlowNet decoder (1x1 conv 256-64 on concat(conv6, tiled
  action-conditioned feature); at each of conv5..conv2: deconv 4x4 stride 2 to 32 channels, concat with
  the skip and the 2x up-sampled flow, predict flow with a 3x3 conv; a 3x3 mask conv at conv2: 242,146,
  vt's decoder) plus one more 64-64 4x4 deconv (65,536) at the conv6 level. As vtmodels/heads.py records,
  the released decoder up-samples the conv6 level twice (2 -> 4 -> 8 px at 128 px input) before meeting
  conv5 (4 px) and crops the top-left quarter; that is what is built here (level 6's flow is predicted on
  the 4 px map; the table does not say where, and it costs under 0.1 MFLOP either way).

The F/T convolutions pad one sample on the left (causal; 32 -> 16 -> ... -> 1 samples). vtmodels/encoders.py
records that the released ``CausalConv1D`` pads both sides and crops the right end (one output more per
layer before the crop): that changes what the encoder sees, not the work, which is 0.1 % of the model's.

Inputs: ``forward`` takes the released model's own inputs (rgb (B, 3, S, S), depth (B, 1, S, S), ft
(B, 32, 6), proprio (B, 8), action (B, 4)). :func:`reference_batch` adapts one of vt's raw batches
(vtmodels.bench.synthetic_batch, the loader's keys) to them - the point is equal work, not equal meaning:

* proprio: the first 8 of vt's 13 columns; action: vt's 3 columns and a zero 4th (yaw);
  end-effector target: vt's 3 columns and a zero 4th;
* pairing: the released data set holds paired and unpaired samples, each run through the model once;
  here the odd rows are the unpaired ones (F/T and proprio taken from ``ft_partner`` / ``proprio_partner``),
  so a batch costs one forward pass per row, as in the released trainer (vt's model encodes the haptics of
  every row twice, aligned and misaligned);
* the flow label and mask, and the contact label, are vt's.

At image sizes other than 128 px the encoders' linear layers take the conv6 map flattened at that size
(128 x 1 x 1 at 32 and 64 px), so counts other than the 128 px ones differ from the table.

Losses (the released weights): flow endpoint error averaged over all pixels x 10, flow-mask BCE x 1, KL to
N(0, I) x 0.05, contact BCE x 1, pairing BCE x 0.5 (paired rows) + x 0.5 (unpaired rows), end-effector MSE
x 1. Training: Adam, lr 1e-4 (:class:`ReferenceTrainer`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .heads import masked_flow_output

LEAKY_SLOPE = 0.1
Z_DIM = 128
IMAGE_CHANNELS = (16, 32, 64, 64, 128, 128)
IMAGE_KERNELS = (7, 5, 5, 3, 3, 3)
DEPTH_CHANNELS = (32, 64, 64, 64, 128, 128)
DEPTH_KERNELS = (3, 3, 4, 3, 3, 3)
FT_CHANNELS = (16, 32, 64, 128, 2 * Z_DIM)
FT_WINDOW = 32
PROPRIO_WIDTHS = (8, 32, 64, 128, 2 * Z_DIM)
ACTION_WIDTHS = (4, 32, 32)
EE_WIDTHS = (Z_DIM, 128, 64, 32, 4)
VAR_EPS = 1e-8

FLOW_WEIGHT, FLOW_MASK_WEIGHT, KL_WEIGHT = 10.0, 1.0, 0.05
CONTACT_WEIGHT, PAIRED_WEIGHT, UNPAIRED_WEIGHT, EE_WEIGHT = 1.0, 0.5, 0.5, 1.0


def _leaky() -> nn.LeakyReLU:
    return nn.LeakyReLU(LEAKY_SLOPE)


def _mlp(widths: tuple[int, ...]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for cin, cout in zip(widths[:-1], widths[1:]):
        layers += [nn.Linear(cin, cout), _leaky()]
    return nn.Sequential(*layers)


def _conv_out(size: int, kernel: int) -> int:
    """Output size of a stride-2 conv with padding (kernel - 1) // 2."""
    return (size + 2 * ((kernel - 1) // 2) - kernel) // 2 + 1


class ReferenceConvEncoder(nn.Module):
    """Six stride-2 convs with LeakyReLU, flatten, Linear to 2 x z_dim, LeakyReLU. Returns (code, skips)."""

    def __init__(self, in_channels: int, channels: tuple[int, ...], kernels: tuple[int, ...], image_size: int):
        super().__init__()
        convs, cin, size = [], in_channels, image_size
        for cout, k in zip(channels, kernels):
            convs.append(nn.Sequential(nn.Conv2d(cin, cout, k, stride=2, padding=(k - 1) // 2), _leaky()))
            cin, size = cout, _conv_out(size, k)
        self.convs = nn.ModuleList(convs)
        self.fc = nn.Sequential(nn.Linear(cin * size * size, 2 * Z_DIM), _leaky())

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        maps = []
        for conv in self.convs:
            x = conv(x)
            maps.append(x)
        return self.fc(torch.flatten(x, 1)), maps[1:]  # skips: conv2..conv6


class ReferenceForceTorqueEncoder(nn.Module):
    """tanh, then five causal Conv1d (kernel 2, stride 2, one sample of left padding) over the 32 x 6 window."""

    def __init__(self):
        super().__init__()
        convs, cin = [], 6
        for cout in FT_CHANNELS:
            convs += [nn.Conv1d(cin, cout, 2, stride=2), _leaky()]
            cin = cout
        self.convs = nn.ModuleList(convs)

    def forward(self, ft: torch.Tensor) -> torch.Tensor:  # (B, 32, 6)
        x = torch.tanh(ft).transpose(1, 2)
        for layer in self.convs:
            x = layer(F.pad(x, (1, 0)) if isinstance(layer, nn.Conv1d) else x)
        return torch.flatten(x, 1)  # (B, 256): 32 -> 16 -> 8 -> 4 -> 2 -> 1 samples


def _deconv(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.ConvTranspose2d(cin, cout, 4, 2, 1, bias=False), _leaky())


def _predict_flow(cin: int) -> nn.Conv2d:
    return nn.Conv2d(cin, 2, 3, 1, 1, bias=False)


def _upsample_flow() -> nn.ConvTranspose2d:
    return nn.ConvTranspose2d(2, 2, 4, 2, 1, bias=False)


def _crop(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    return x[..., :ref.shape[-2], :ref.shape[-1]]


class ReferenceFlowDecoder(nn.Module):
    """FlowNet-style flow and mask decoder with the released conv6 level's double up-sampling (see module doc)."""

    def __init__(self, deconv_width: int = 32):
        super().__init__()
        c2, c3, c4, c5, c6 = IMAGE_CHANNELS[1:]
        self.in_conv = nn.Sequential(nn.Conv2d(c6 + Z_DIM, 64, 1), _leaky())
        self.deconv6 = _deconv(64, 64)
        self.predict6 = _predict_flow(64)
        self.up6 = _upsample_flow()
        self.deconv5 = _deconv(64, deconv_width)
        cat5 = c5 + deconv_width + 2
        self.predict5, self.up5, self.deconv4 = _predict_flow(cat5), _upsample_flow(), _deconv(cat5, deconv_width)
        cat4 = c4 + deconv_width + 2
        self.predict4, self.up4, self.deconv3 = _predict_flow(cat4), _upsample_flow(), _deconv(cat4, deconv_width)
        cat3 = c3 + deconv_width + 2
        self.predict3, self.up3, self.deconv2 = _predict_flow(cat3), _upsample_flow(), _deconv(cat3, deconv_width)
        cat2 = c2 + deconv_width + 2
        self.predict2 = _predict_flow(cat2)
        self.mask = nn.Conv2d(cat2, 1, 3, 1, 1, bias=False)

    def forward(self, feature: torch.Tensor, skips: list[torch.Tensor], out_size: tuple[int, int]):
        conv2, conv3, conv4, conv5, conv6 = skips
        tiled = feature[:, :, None, None].expand(-1, -1, *conv6.shape[-2:])
        x6 = self.deconv6(self.in_conv(torch.cat([conv6, tiled], dim=1)))  # conv6 level, up-sampled once
        flow6 = self.predict6(x6)
        x = torch.cat([conv5, _crop(self.deconv5(x6), conv5), _crop(self.up6(flow6), conv5)], dim=1)
        flow = self.predict5(x)
        for deconv, up, predict, skip in ((self.deconv4, self.up5, self.predict4, conv4),
                                          (self.deconv3, self.up4, self.predict3, conv3),
                                          (self.deconv2, self.up3, self.predict2, conv2)):
            x = torch.cat([skip, _crop(deconv(x), skip), _crop(up(flow), skip)], dim=1)
            flow = predict(x)
        return masked_flow_output(self.mask, x, flow, out_size)


def _gaussian(code: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    mu, raw = torch.chunk(code, 2, dim=-1)
    return mu, F.softplus(raw) + VAR_EPS


class ReferenceModel(nn.Module):
    """The released model's layers (see the module docstring). ``forward(inputs) -> dict`` of outputs."""

    def __init__(self, image_size: int = 128):
        super().__init__()
        if image_size < 32:
            raise ValueError(f"image_size must be at least 32 (the flow decoder's conv2 map is S/4), got {image_size}")
        self.image_size = image_size
        self.image_encoder = ReferenceConvEncoder(3, IMAGE_CHANNELS, IMAGE_KERNELS, image_size)
        self.depth_encoder = ReferenceConvEncoder(1, DEPTH_CHANNELS, DEPTH_KERNELS, image_size)
        self.ft_encoder = ReferenceForceTorqueEncoder()
        self.proprio_encoder = _mlp(PROPRIO_WIDTHS)
        self.action_encoder = _mlp(ACTION_WIDTHS)
        self.prior_mu = nn.Parameter(torch.zeros(1, Z_DIM), requires_grad=False)
        self.prior_var = nn.Parameter(torch.ones(1, Z_DIM), requires_grad=False)
        self.action_feature = _mlp((Z_DIM + ACTION_WIDTHS[-1], 128, Z_DIM))
        self.flow_decoder = ReferenceFlowDecoder()
        self.contact_head = nn.Linear(Z_DIM, 1)
        self.pairing_head = nn.Linear(Z_DIM, 1)
        layers = list(_mlp(EE_WIDTHS))
        self.ee_head = nn.Sequential(*layers[:-1])  # no activation on the regression output
        for m in self.modules():
            if isinstance(m, (nn.Conv1d, nn.Conv2d, nn.ConvTranspose2d)):
                nn.init.kaiming_normal_(m.weight, a=LEAKY_SLOPE, nonlinearity="leaky_relu")
                if m.bias is not None:
                    nn.init.zeros_(m.bias)

    def part_parameter_counts(self) -> dict[str, int]:
        """Parameters per row of paper.md's table (fusion: the fixed prior)."""
        parts = {"image_encoder": self.image_encoder, "depth_encoder": self.depth_encoder,
                 "ft_encoder": self.ft_encoder, "proprio_encoder": self.proprio_encoder,
                 "action_encoder": self.action_encoder, "action_feature": self.action_feature,
                 "flow_decoder": self.flow_decoder, "contact_head": self.contact_head,
                 "pairing_head": self.pairing_head, "ee_head": self.ee_head}
        counts = {k: sum(p.numel() for p in m.parameters()) for k, m in parts.items()}
        counts["fusion"] = self.prior_mu.numel() + self.prior_var.numel()
        return counts

    def forward(self, inputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        image_code, skips = self.image_encoder(inputs["rgb"])
        depth_code, _ = self.depth_encoder(inputs["depth"])
        codes = [image_code, depth_code, self.ft_encoder(inputs["ft"]), self.proprio_encoder(inputs["proprio"])]
        mus, variances = zip(*(_gaussian(c) for c in codes))
        b = image_code.shape[0]
        mus = torch.stack([*mus, self.prior_mu.expand(b, -1)], dim=1)
        variances = torch.stack([*variances, self.prior_var.expand(b, -1)], dim=1)
        precision = 1.0 / variances
        var = 1.0 / precision.sum(dim=1)
        mu = var * (mus * precision).sum(dim=1)
        z = mu + var.sqrt() * torch.randn_like(mu)
        feature = self.action_feature(torch.cat([z, self.action_encoder(inputs["action"])], dim=1))
        flow, mask_logit = self.flow_decoder(feature, skips, tuple(inputs["rgb"].shape[-2:]))
        return {"z": z, "mu": mu, "var": var, "flow": flow, "flow_mask_logit": mask_logit,
                "contact_logit": self.contact_head(feature).squeeze(-1),
                "pairing_logit": self.pairing_head(z).squeeze(-1), "ee_next": self.ee_head(feature)}


def reference_batch(raw: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """vt's raw batch as the released model's inputs and labels (see the module docstring)."""
    b = raw["rgb"].shape[0]
    unpaired = (torch.arange(b) % 2 == 1)
    rows = unpaired[:, None]
    proprio = torch.where(rows, raw["proprio_partner"][:, :8], raw["proprio"][:, :8])
    ft = torch.where(rows[:, :, None], raw["ft_partner"], raw["ft"])
    return {"rgb": raw["rgb"], "depth": raw["depth"], "ft": ft, "proprio": proprio,
            "action": F.pad(raw["action"], (0, 1)), "flow": raw["flow"], "flow_mask": raw["flow_mask"],
            "contact_next": raw["contact_next"], "ee_next": F.pad(raw["ee_next"], (0, 1)),
            "paired": (~unpaired).to(raw["rgb"].dtype)}


def reference_losses(out: dict[str, torch.Tensor], batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The released loss terms, each times its weight, and their sum ``total``."""
    epe = torch.linalg.vector_norm(out["flow"] - batch["flow"], dim=1)
    paired = batch["paired"]
    pair_bce = F.binary_cross_entropy_with_logits(out["pairing_logit"], paired, reduction="none")
    n_paired = paired.sum().clamp_min(1.0)
    n_unpaired = (1 - paired).sum().clamp_min(1.0)
    mu, var = out["mu"], out["var"]
    terms = {
        "flow": FLOW_WEIGHT * epe.mean(),
        "flow_mask": FLOW_MASK_WEIGHT * F.binary_cross_entropy_with_logits(out["flow_mask_logit"], batch["flow_mask"]),
        "kl": KL_WEIGHT * (0.5 * (var + mu.pow(2) - 1.0 - var.log()).sum(dim=1)).mean(),
        "contact": CONTACT_WEIGHT * F.binary_cross_entropy_with_logits(out["contact_logit"], batch["contact_next"]),
        "paired": PAIRED_WEIGHT * (pair_bce * paired).sum() / n_paired,
        "unpaired": UNPAIRED_WEIGHT * (pair_bce * (1 - paired)).sum() / n_unpaired,
        "ee": EE_WEIGHT * F.mse_loss(out["ee_next"], batch["ee_next"]),
    }
    terms["total"] = torch.stack(list(terms.values())).sum()
    return terms


class ReferenceTrainer:
    """One released-style training step: adapt the batch, forward, the released losses, Adam (lr 1e-4)."""

    def __init__(self, image_size: int = 128, seed: int = 0, device: str | torch.device = "cpu"):
        torch.manual_seed(seed)
        self.device = torch.device(device)
        self.model = ReferenceModel(image_size).to(self.device).train()
        self.optimizer = torch.optim.Adam([p for p in self.model.parameters() if p.requires_grad], lr=1e-4)

    def step(self, raw: dict[str, torch.Tensor]) -> float:
        """One step on `raw` (host tensors, as a loader gives them: moved to the trainer's device here)."""
        batch = {k: v.to(self.device, non_blocking=True) for k, v in reference_batch(raw).items()}
        terms = reference_losses(self.model(batch), batch)
        self.optimizer.zero_grad(set_to_none=True)
        terms["total"].backward()
        self.optimizer.step()
        return float(terms["total"].detach())
