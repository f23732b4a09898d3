"""A compact RAFT (Teed & Deng, ECCV 2020) whose parameter names match torchvision's ``raft_small``/``raft_large``.

Written for this project so that the torchvision checkpoints (``raft_small_C_T_V2-01064c6d.pth``,
``raft_large_C_T_SKHT_V2-ff5fadd5.pth``, ...) load with ``load_state_dict`` without importing torchvision,
which is not installable here. The layer layout mirrors the published architecture: a feature and a context
encoder downsampling by 8, an all-pairs correlation pyramid looked up around the current estimate, a
convolutional GRU update block, and convex (large) or bilinear (small) upsampling.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as nnf
from torch import nn

__all__ = ["RaftSpec", "RAFT_SMALL", "RAFT_LARGE", "Raft", "build_raft"]

Norm = Literal["instance", "batch", "none"]


@dataclass(frozen=True)
class RaftSpec:
    """Hyper-parameters of one RAFT variant (torchvision's values)."""

    feature_layers: tuple[int, int, int, int, int]
    context_layers: tuple[int, int, int, int, int]
    bottleneck: bool  # bottleneck residual blocks (small) or plain residual blocks (large)
    context_norm: Norm
    corr_levels: int
    corr_radius: int
    motion_corr_layers: tuple[int, ...]
    motion_flow_layers: tuple[int, int]
    motion_out: int
    hidden: int
    gru_kernels: tuple[tuple[int, int], ...]
    flow_head_hidden: int
    convex_upsampling: bool


RAFT_SMALL = RaftSpec((32, 32, 64, 96, 128), (32, 32, 64, 96, 160), True, "none", 4, 3, (96,), (64, 32), 82, 96,
                      ((3, 3),), 128, False)  # fmt: skip
RAFT_LARGE = RaftSpec((64, 64, 96, 128, 256), (64, 64, 96, 128, 256), False, "batch", 4, 4, (256, 192), (128, 64),
                      128, 128, ((1, 5), (5, 1)), 256, True)  # fmt: skip


def conv_norm_act(
    cin: int, cout: int, kernel: int, *, stride: int = 1, norm: Norm = "none", act: bool = True
) -> nn.Sequential:
    """conv -> [norm] -> [ReLU], as a Sequential so the parameter names are ``0.weight``, ``1.running_mean``, ..."""
    layers: list[nn.Module] = [nn.Conv2d(cin, cout, kernel, stride=stride, padding=(kernel - 1) // 2, bias=True)]
    if norm == "instance":
        layers.append(nn.InstanceNorm2d(cout))
    elif norm == "batch":
        layers.append(nn.BatchNorm2d(cout))
    if act:
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class ResidualBlock(nn.Module):
    def __init__(self, cin: int, cout: int, *, norm: Norm, stride: int) -> None:
        super().__init__()
        self.convnormrelu1 = conv_norm_act(cin, cout, 3, stride=stride, norm=norm)
        self.convnormrelu2 = conv_norm_act(cout, cout, 3, norm=norm)
        self.downsample = (
            nn.Identity() if stride == 1 else conv_norm_act(cin, cout, 1, stride=stride, norm=norm, act=False)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return nnf.relu(self.downsample(x) + self.convnormrelu2(self.convnormrelu1(x)))


class BottleneckBlock(nn.Module):
    def __init__(self, cin: int, cout: int, *, norm: Norm, stride: int) -> None:
        super().__init__()
        mid = cout // 4
        self.convnormrelu1 = conv_norm_act(cin, mid, 1, norm=norm)
        self.convnormrelu2 = conv_norm_act(mid, mid, 3, stride=stride, norm=norm)
        self.convnormrelu3 = conv_norm_act(mid, cout, 1, norm=norm)
        self.downsample = (
            nn.Identity() if stride == 1 else conv_norm_act(cin, cout, 1, stride=stride, norm=norm, act=False)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.convnormrelu3(self.convnormrelu2(self.convnormrelu1(x)))
        return nnf.relu(self.downsample(x) + y)


class Encoder(nn.Module):
    """Downsamples by 8: a 7x7 stride-2 stem, three stages of two blocks (strides 1, 2, 2), a 1x1 projection."""

    def __init__(self, layers: tuple[int, int, int, int, int], *, bottleneck: bool, norm: Norm) -> None:
        super().__init__()
        block = BottleneckBlock if bottleneck else ResidualBlock
        self.convnormrelu = conv_norm_act(3, layers[0], 7, stride=2, norm=norm)
        stages = []
        for cin, cout, stride in ((layers[0], layers[1], 1), (layers[1], layers[2], 2), (layers[2], layers[3], 2)):
            stages.append(
                nn.Sequential(block(cin, cout, norm=norm, stride=stride), block(cout, cout, norm=norm, stride=1))
            )
        self.layer1, self.layer2, self.layer3 = stages
        self.conv = nn.Conv2d(layers[3], layers[4], 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(self.layer3(self.layer2(self.layer1(self.convnormrelu(x)))))


class MotionEncoder(nn.Module):
    def __init__(self, corr_channels: int, spec: RaftSpec) -> None:
        super().__init__()
        c = spec.motion_corr_layers
        self.convcorr1 = conv_norm_act(corr_channels, c[0], 1)
        self.convcorr2: nn.Module = conv_norm_act(c[0], c[1], 3) if len(c) == 2 else nn.Identity()
        f0, f1 = spec.motion_flow_layers
        self.convflow1 = conv_norm_act(2, f0, 7)
        self.convflow2 = conv_norm_act(f0, f1, 3)
        self.conv = conv_norm_act(c[-1] + f1, spec.motion_out - 2, 3)

    def forward(self, flow: torch.Tensor, corr: torch.Tensor) -> torch.Tensor:
        c = self.convcorr2(self.convcorr1(corr))
        f = self.convflow2(self.convflow1(flow))
        return torch.cat([self.conv(torch.cat([c, f], dim=1)), flow], dim=1)


class ConvGRU(nn.Module):
    def __init__(self, cin: int, hidden: int, kernel: tuple[int, int]) -> None:
        super().__init__()
        pad = (kernel[0] // 2, kernel[1] // 2)
        self.convz = nn.Conv2d(hidden + cin, hidden, kernel, padding=pad)
        self.convr = nn.Conv2d(hidden + cin, hidden, kernel, padding=pad)
        self.convq = nn.Conv2d(hidden + cin, hidden, kernel, padding=pad)

    def forward(self, h: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        hx = torch.cat([h, x], dim=1)
        z = torch.sigmoid(self.convz(hx))
        r = torch.sigmoid(self.convr(hx))
        q = torch.tanh(self.convq(torch.cat([r * h, x], dim=1)))
        return (1 - z) * h + z * q


class RecurrentBlock(nn.Module):
    def __init__(self, cin: int, spec: RaftSpec) -> None:
        super().__init__()
        self.convgru1 = ConvGRU(cin, spec.hidden, spec.gru_kernels[0])
        self.convgru2 = ConvGRU(cin, spec.hidden, spec.gru_kernels[1]) if len(spec.gru_kernels) == 2 else None

    def forward(self, h: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        h = self.convgru1(h, x)
        return self.convgru2(h, x) if self.convgru2 is not None else h


class FlowHead(nn.Module):
    def __init__(self, cin: int, hidden: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, hidden, 3, padding=1)
        self.conv2 = nn.Conv2d(hidden, 2, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv2(nnf.relu(self.conv1(x)))


class UpdateBlock(nn.Module):
    def __init__(self, corr_channels: int, spec: RaftSpec) -> None:
        super().__init__()
        context_channels = spec.context_layers[-1] - spec.hidden
        self.motion_encoder = MotionEncoder(corr_channels, spec)
        self.recurrent_block = RecurrentBlock(spec.motion_out + context_channels, spec)
        self.flow_head = FlowHead(spec.hidden, spec.flow_head_hidden)


class MaskPredictor(nn.Module):
    def __init__(self, hidden: int) -> None:
        super().__init__()
        self.convrelu = conv_norm_act(hidden, 256, 3)
        self.conv = nn.Conv2d(256, 8 * 8 * 9, 1)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return 0.25 * self.conv(self.convrelu(h))  # RAFT's gradient down-weighting, kept for the trained weights


def _sample(volume: torch.Tensor, coords: torch.Tensor) -> torch.Tensor:
    """Bilinear lookup of ``volume`` (N, C, h, w) at absolute pixel ``coords`` (N, ..., 2) as (x, y)."""
    h, w = volume.shape[-2:]
    x = 2 * coords[..., 0] / max(w - 1, 1) - 1
    y = 2 * coords[..., 1] / max(h - 1, 1) - 1
    return nnf.grid_sample(volume, torch.stack([x, y], dim=-1), mode="bilinear", align_corners=True)


class Raft(nn.Module):
    """RAFT: ``model(image1, image2, iterations)`` -> (B, 2, H, W) flow in pixels, images (B, 3, H, W) in [-1, 1]
    with H and W multiples of 8."""

    def __init__(self, spec: RaftSpec) -> None:
        super().__init__()
        self.spec = spec
        self.feature_encoder = Encoder(spec.feature_layers, bottleneck=spec.bottleneck, norm="instance")
        self.context_encoder = Encoder(spec.context_layers, bottleneck=spec.bottleneck, norm=spec.context_norm)
        corr_channels = spec.corr_levels * (2 * spec.corr_radius + 1) ** 2
        self.update_block = UpdateBlock(corr_channels, spec)
        self.mask_predictor = MaskPredictor(spec.hidden) if spec.convex_upsampling else None

    def _pyramid(self, f1: torch.Tensor, f2: torch.Tensor) -> list[torch.Tensor]:
        b, c, h, w = f1.shape
        corr = torch.matmul(f1.view(b, c, h * w).transpose(1, 2), f2.view(b, c, h * w)) / c**0.5
        level = corr.view(b * h * w, 1, h, w)
        pyramid = [level]
        for _ in range(self.spec.corr_levels - 1):
            level = nnf.avg_pool2d(level, 2, stride=2)
            pyramid.append(level)
        return pyramid

    def _lookup(self, pyramid: list[torch.Tensor], coords: torch.Tensor) -> torch.Tensor:
        r = self.spec.corr_radius
        b, _, h, w = coords.shape
        d = torch.linspace(-r, r, 2 * r + 1, device=coords.device)
        # The first window axis offsets x and the second y, as in the reference code the weights were trained with.
        delta = torch.stack(torch.meshgrid(d, d, indexing="ij"), dim=-1).view(1, 2 * r + 1, 2 * r + 1, 2)
        centres = coords.permute(0, 2, 3, 1).reshape(b * h * w, 1, 1, 2)
        out = []
        for i, level in enumerate(pyramid):
            out.append(_sample(level, centres / 2**i + delta).view(b, h, w, -1))
        return torch.cat(out, dim=-1).permute(0, 3, 1, 2).contiguous()

    @staticmethod
    def _upsample(flow: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        b, c, h, w = flow.shape
        if mask is None:
            return 8 * nnf.interpolate(flow, size=(8 * h, 8 * w), mode="bilinear", align_corners=True)
        weights = torch.softmax(mask.view(b, 1, 9, 8, 8, h, w), dim=2)  # convex combination of the 3x3 neighbours
        neighbours = nnf.unfold(8 * flow, kernel_size=3, padding=1).view(b, c, 9, 1, 1, h, w)
        up = (weights * neighbours).sum(dim=2)
        return up.permute(0, 1, 4, 2, 5, 3).reshape(b, c, 8 * h, 8 * w)

    def forward(self, image1: torch.Tensor, image2: torch.Tensor, iterations: int = 12) -> torch.Tensor:
        b, _, h, w = image1.shape
        if image2.shape != image1.shape or h % 8 or w % 8:
            raise ValueError(
                f"RAFT needs two same-sized images with sides divisible by 8, got {image1.shape}, {image2.shape}"
            )
        f1, f2 = torch.chunk(self.feature_encoder(torch.cat([image1, image2], dim=0)), 2, dim=0)
        pyramid = self._pyramid(f1, f2)
        hidden, context = torch.split(
            self.context_encoder(image1), [self.spec.hidden, self.spec.context_layers[-1] - self.spec.hidden], dim=1
        )
        hidden, context = torch.tanh(hidden), nnf.relu(context)
        ys, xs = torch.meshgrid(
            torch.arange(h // 8, device=image1.device), torch.arange(w // 8, device=image1.device), indexing="ij"
        )
        coords0 = torch.stack([xs, ys], dim=0).float()[None].expand(b, -1, -1, -1)
        coords1 = coords0.clone()
        ub = self.update_block
        for _ in range(iterations):
            corr = self._lookup(pyramid, coords1)
            motion = ub.motion_encoder(coords1 - coords0, corr)
            hidden = ub.recurrent_block(hidden, torch.cat([context, motion], dim=1))
            coords1 = coords1 + ub.flow_head(hidden)
        mask = self.mask_predictor(hidden) if self.mask_predictor is not None else None
        return self._upsample(coords1 - coords0, mask)


def build_raft(variant: Literal["small", "large"]) -> Raft:
    """An untrained RAFT of the given torchvision variant."""
    return Raft(RAFT_SMALL if variant == "small" else RAFT_LARGE)
