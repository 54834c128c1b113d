"""Modality encoders of the vision-and-touch representation (Lee et al., ICRA 2019 / T-RO 2020).

Every modality encoder maps its input to ``2 * z_dim`` values through its own final linear layer
(no activation after it): the first half is the Gaussian mean, the second half the variance
parameter of that modality's expert (``softplus(.) + 1e-8`` is applied in :mod:`vtmodels.fusion`).

Differences from the authors' released code (github.com/stanford-iprl-lab/multimodal_representation), deliberate:

* Output layers are linear. The released encoders end in LeakyReLU, which squashes negative
  means / variance parameters by 10x.
* The F/T encoder's strided causal convolutions really see the whole window. The released
  ``CausalConv1D`` pads one sample on *both* sides and crops the right end; with stride 2 the
  kept windows are ``[pad, x0], [x1, x2], ...`` at every layer, so after five layers the code depends
  on sample 0 only (the *oldest* F/T reading of the 32) - checked numerically. Here the padding is on
  the left only and just large enough that the last window ends on the newest sample; for the
  32-sample window with kernel 2 / stride 2 no padding is needed, every sample is used once.
* The conv encoders end with adaptive average pooling to the 2 x 2 map the linear layer expects
  (what a 128 px input gives), so 32, 64, 128 and 224 px inputs all work with the same weights.
  Channel widths are fixed (3-16-32-64-64-128-128); the linear layer maps 512 -> 2 * z_dim for any
  z_dim (the released code tied conv6's width to z_dim).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

LEAKY_SLOPE = 0.1

IMAGE_CHANNELS = (16, 32, 64, 64, 128, 128)
IMAGE_KERNELS = (7, 5, 5, 3, 3, 3)
DEPTH_CHANNELS = (32, 64, 64, 64, 128, 128)
DEPTH_KERNELS = (3, 3, 4, 3, 3, 3)
FT_CHANNELS = (16, 32, 64, 128)  # four hidden causal convs; the fifth (-> 2 z_dim) is the output layer
FT_WINDOW = 32
FT_AXES = 6
PROPRIO_HIDDEN = (32, 64, 128)
ACTION_HIDDEN = (32, 32)


def _leaky() -> nn.LeakyReLU:
    return nn.LeakyReLU(LEAKY_SLOPE)


def init_weights(module: nn.Module) -> None:
    """Kaiming-normal init of (transposed) convolutions with zero bias, as in the released code."""
    for m in module.modules():
        if isinstance(m, (nn.Conv1d, nn.Conv2d, nn.ConvTranspose2d)):
            nn.init.kaiming_normal_(m.weight, a=LEAKY_SLOPE, nonlinearity="leaky_relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)


class SpatialSoftmax(nn.Module):
    """Feature points (Levine et al. 2016; Finn et al. 2016): a 1 x 1 convolution makes K maps, each a
    softmax over its pixels (a learned temperature), and the expected column and row of each distribution,
    in [-1, 1] (pixel centres), are the output: (B, 2K), the x of every point then every y. Where something
    is in the image becomes a number, not a pattern of activations that a pooled linear layer must decode."""

    def __init__(self, in_channels: int, keypoints: int):
        super().__init__()
        self.keypoints = keypoints
        self.conv = nn.Conv2d(in_channels, keypoints, 1)
        self.log_temperature = nn.Parameter(torch.zeros(()))

    @staticmethod
    def grid(size: int, like: torch.Tensor) -> torch.Tensor:
        """The centres of `size` pixels along an axis, in [-1, 1]: -1 + (2i + 1) / size."""
        return (torch.arange(size, dtype=like.dtype, device=like.device) * 2 + 1) / size - 1

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        maps = self.conv(x)
        b, k, h, w = maps.shape
        attention = torch.softmax(maps.reshape(b, k, h * w) * torch.exp(-self.log_temperature), dim=-1)
        attention = attention.reshape(b, k, h, w)
        xs = (attention.sum(dim=2) * self.grid(w, maps)).sum(dim=-1)  # (B, K): expected column
        ys = (attention.sum(dim=3) * self.grid(h, maps)).sum(dim=-1)  # (B, K): expected row
        return torch.cat([xs, ys], dim=1)


def coordinate_channels(x: torch.Tensor) -> torch.Tensor:
    """x (B, C, H, W) with two more channels: each pixel's column and row centre in [-1, 1] (CoordConv)."""
    b, _, h, w = x.shape
    cols = SpatialSoftmax.grid(w, x).view(1, 1, 1, w).expand(b, 1, h, w)
    rows = SpatialSoftmax.grid(h, x).view(1, 1, h, 1).expand(b, 1, h, w)
    return torch.cat([x, cols, rows], dim=1)


KEYPOINT_LAYER = 2  # feature points on conv3's map: 1/8 of the input (8 x 8 at 64 px, 16 x 16 at 128 px)


class ConvEncoder(nn.Module):
    """Six stride-2 'same'-padded convolutions with LeakyReLU(0.1), adaptive pooling, linear output.

    ``forward(x) -> (params, skips)``: ``params`` is (B, 2 * z_dim); ``skips`` are the conv2..conv6
    feature maps (finest first), used by the optical-flow decoder.

    vt's options (off by default: the paper's encoder): ``keypoints`` K > 0 adds a SpatialSoftmax on conv3's
    feature map whose 2K coordinates join the pooled features in the output layer; ``coords`` adds two
    coordinate channels to the input (CoordConv).
    """

    def __init__(
        self,
        z_dim: int,
        in_channels: int,
        channels: tuple[int, ...],
        kernels: tuple[int, ...],
        pooled_size: tuple[int, int] = (2, 2),
        keypoints: int = 0,
        coords: bool = False,
    ):
        super().__init__()
        if len(channels) != len(kernels):
            raise ValueError("channels and kernels must have the same length")
        self.z_dim = z_dim
        self.channels = tuple(channels)
        self.pooled_size = tuple(pooled_size)
        self.coords = bool(coords)
        layers = []
        cin = in_channels + (2 if coords else 0)
        for cout, k in zip(channels, kernels):
            layers.append(nn.Sequential(nn.Conv2d(cin, cout, k, stride=2, padding=(k - 1) // 2), _leaky()))
            cin = cout
        self.convs = nn.ModuleList(layers)
        self.keypoints = SpatialSoftmax(channels[KEYPOINT_LAYER], keypoints) if keypoints else None
        self.out = nn.Linear(cin * pooled_size[0] * pooled_size[1] + 2 * keypoints, 2 * z_dim)
        init_weights(self)

    @property
    def skip_channels(self) -> tuple[int, ...]:
        """Channels of the skip features conv2..conv6."""
        return self.channels[1:]

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
        if self.coords:
            x = coordinate_channels(x)
        feats = []
        for conv in self.convs:
            x = conv(x)
            feats.append(x)
        pooled = F.adaptive_avg_pool2d(x, self.pooled_size).flatten(1)
        if self.keypoints is not None:
            pooled = torch.cat([pooled, self.keypoints(feats[KEYPOINT_LAYER])], dim=1)
        return self.out(pooled), tuple(feats[1:])


class ImageEncoder(ConvEncoder):
    """RGB encoder (FlowNet-style): 3-16-32-64-64-128-128, kernels 7,5,5,3,3,3; Linear 512 -> 2 z_dim.

    Input (B, 3, H, W) in [0, 1]; it is mapped to [-1, 1] inside (a fixed affine, not dataset stats).
    456,160 parameters at z_dim = 128, as in the paper's table (without vt's keypoints / coords options).
    """

    def __init__(self, z_dim: int = 128, keypoints: int = 0, coords: bool = False):
        super().__init__(z_dim, 3, IMAGE_CHANNELS, IMAGE_KERNELS, keypoints=keypoints, coords=coords)

    def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
        return super().forward(image * 2.0 - 1.0)


class DepthEncoder(ConvEncoder):
    """Depth encoder: 1-32-64-64-64-128-128, kernels 3,3,4,3,3,3; Linear 512 -> 2 z_dim.

    Input (B, 1, H, W) in metres, used as given. 474,112 parameters at z_dim = 128 (paper's table).
    """

    def __init__(self, z_dim: int = 128, keypoints: int = 0, coords: bool = False):
        super().__init__(z_dim, 1, DEPTH_CHANNELS, DEPTH_KERNELS, keypoints=keypoints, coords=coords)


class CausalConv1d(nn.Conv1d):
    """Strided 1-D convolution that pads on the left only (output t never sees inputs after it).

    The left padding is the smallest that makes the last window end exactly on the newest sample,
    so no sample at the end of the window is dropped (see the module docstring for the released bug).
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 2, stride: int = 2):
        super().__init__(in_channels, out_channels, kernel_size, stride=stride, padding=0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        k, s, length = self.kernel_size[0], self.stride[0], x.shape[-1]
        pad = max(k - length, 0)
        pad += (-(length + pad - k)) % s
        if pad:
            x = F.pad(x, (pad, 0))
        return super().forward(x)


class ForceTorqueEncoder(nn.Module):
    """F/T encoder: tanh of the (B, 32, 6) window, channels-first, 5 causal Conv1d (kernel 2, stride 2).

    Channels 6-16-32-64-128 with LeakyReLU, then the fifth layer 128 x 2 -> 2 z_dim is the linear output
    layer: on the length-2 map left by four stride-2 layers, a kernel-2 stride-2 conv *is* a linear layer
    on the flattened (128 x 2) map, so it is written as ``nn.Linear(256, 2 z_dim)`` (same 65,792
    parameters at z_dim = 128; total 87,728 as in the paper's table). An adaptive average pool to length
    2 before it lets other window lengths work.
    """

    def __init__(self, z_dim: int = 128, axes: int = FT_AXES):
        super().__init__()
        self.z_dim = z_dim
        layers = []
        cin = axes
        for cout in FT_CHANNELS:
            layers += [CausalConv1d(cin, cout, 2, 2), _leaky()]
            cin = cout
        self.convs = nn.Sequential(*layers)
        self.out = nn.Linear(cin * 2, 2 * z_dim)
        init_weights(self)

    def forward(self, ft: torch.Tensor) -> torch.Tensor:
        if ft.dim() != 3:
            raise ValueError(f"ft must be (B, T, 6), got shape {tuple(ft.shape)}")
        x = torch.tanh(ft).transpose(1, 2)  # (B, 6, T)
        x = self.convs(x)
        if x.shape[-1] != 2:
            x = F.adaptive_avg_pool1d(x, 2)
        return self.out(x.flatten(1))


class ProprioEncoder(nn.Module):
    """Proprioception MLP 13-32-64-128 (LeakyReLU) -> Linear 128 -> 2 z_dim.

    43,904 parameters at z_dim = 128 (paper: 43,744 with 8 inputs; the 160 extra are 5 inputs x 32).
    """

    def __init__(self, z_dim: int = 128, in_dim: int = 13):
        super().__init__()
        self.z_dim = z_dim
        layers = []
        cin = in_dim
        for cout in PROPRIO_HIDDEN:
            layers += [nn.Linear(cin, cout), _leaky()]
            cin = cout
        layers.append(nn.Linear(cin, 2 * z_dim))
        self.net = nn.Sequential(*layers)

    def forward(self, proprio: torch.Tensor) -> torch.Tensor:
        return self.net(proprio)


class ActionEncoder(nn.Module):
    """Action MLP 3-32-32 with LeakyReLU (a hidden code, not an expert). 1,184 parameters
    (paper: 1,216 with a 4-D action including yaw)."""

    def __init__(self, action_dim: int = 3, hidden: tuple[int, ...] = ACTION_HIDDEN):
        super().__init__()
        layers = []
        cin = action_dim
        for cout in hidden:
            layers += [nn.Linear(cin, cout), _leaky()]
            cin = cout
        self.net = nn.Sequential(*layers)
        self.out_dim = cin

    def forward(self, action: torch.Tensor) -> torch.Tensor:
        return self.net(action)


TACTILE_CHANNELS = (16, 32, 32)
TACTILE_GRID = 4  # the shared CNN's map is pooled to this many rows and columns
TACTILE_PAD_FEATURES = 64
TACTILE_SCALE = 10.0  # N: taxel forces are squashed as tanh(f / 10 N) (a press of 10-80 N stays distinguishable)


class TactileEncoder(nn.Module):
    """Tactile encoder for the two pads (seed 002's design): one CNN shared by both pads, their features
    concatenated, an MLP to ``2 * z_dim``.

    Input (B, 2, 3, R, C): pads (left, right), channels (normal, tangential across, tangential towards the
    peg), taxel rows, columns, in N. Per pad: ``tanh(x / TACTILE_SCALE)``, three 3x3 convs 3-16-32-32
    (LeakyReLU; the second and third with stride 2), adaptive average pooling to 4 x 4, Linear 512 -> 64
    with LeakyReLU; the two pads' 64 features concatenated (left first) -> Linear 128 -> 128 LeakyReLU ->
    Linear 128 -> 2 z_dim. Any taxel resolution works with the same weights (the pooling); the pad order
    matters (the right pad is the mirrored view, not the same view).
    """

    def __init__(self, z_dim: int = 128):
        super().__init__()
        self.z_dim = z_dim
        layers, cin = [], 3
        for i, cout in enumerate(TACTILE_CHANNELS):
            layers += [nn.Conv2d(cin, cout, 3, stride=1 if i == 0 else 2, padding=1), _leaky()]
            cin = cout
        self.convs = nn.Sequential(*layers)
        self.pad_out = nn.Sequential(nn.Linear(cin * TACTILE_GRID * TACTILE_GRID, TACTILE_PAD_FEATURES), _leaky())
        self.out = nn.Sequential(nn.Linear(2 * TACTILE_PAD_FEATURES, 128), _leaky(), nn.Linear(128, 2 * z_dim))
        init_weights(self)

    def forward(self, tactile: torch.Tensor) -> torch.Tensor:
        if tactile.dim() != 5 or tactile.shape[1] != 2 or tactile.shape[2] != 3:
            raise ValueError(f"tactile must be (B, 2 pads, 3 channels, rows, columns), got shape "
                             f"{tuple(tactile.shape)}")
        b = tactile.shape[0]
        x = torch.tanh(tactile.flatten(0, 1) / TACTILE_SCALE)  # (2B, 3, R, C): the pads share the CNN
        x = F.adaptive_avg_pool2d(self.convs(x), TACTILE_GRID)
        pads = self.pad_out(x.flatten(1)).reshape(b, 2 * TACTILE_PAD_FEATURES)
        return self.out(pads)
