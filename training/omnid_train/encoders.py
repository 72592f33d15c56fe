"""Observation encoders: per-step feature extractors for each modality.

Each takes one time step's input with the batch and time dimensions merged (N = B * n_obs_steps)
and returns (N, feature_dim). docs/training.md lists every operation for the C++ plugin.
"""
from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn


def group_count(channels: int, group_size: int = 16) -> int:
    """GroupNorm groups replacing a BatchNorm, as Diffusion Policy's replace_bn_with_gn."""
    return max(1, channels // group_size)


class BasicBlock(nn.Module):
    """ResNet basic block with GroupNorm: relu(gn2(conv2(relu(gn1(conv1 x)))) + shortcut(x))."""

    def __init__(self, cin: int, cout: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False)
        self.gn1 = nn.GroupNorm(group_count(cout), cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, stride=1, padding=1, bias=False)
        self.gn2 = nn.GroupNorm(group_count(cout), cout)
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride=stride, bias=False),
                                            nn.GroupNorm(group_count(cout), cout))
        else:
            self.downsample = nn.Identity()

    def forward(self, x):
        out = F.relu(self.gn1(self.conv1(x)))
        out = self.gn2(self.conv2(out))
        return F.relu(out + self.downsample(x))


class ResNetBackbone(nn.Module):
    """stem conv3x3/2 + GN + ReLU, then one BasicBlock per width (first stride 1, others stride 2)."""

    def __init__(self, widths: Sequence[int] = (16, 32, 64), in_channels: int = 3):
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, widths[0], 3, stride=2, padding=1, bias=False)
        self.gn1 = nn.GroupNorm(group_count(widths[0]), widths[0])
        layers = []
        cin = widths[0]
        for i, w in enumerate(widths):
            layers.append(BasicBlock(cin, w, stride=1 if i == 0 else 2))
            cin = w
        self.layers = nn.ModuleList(layers)
        self.out_channels = cin

    def forward(self, x):
        x = F.relu(self.gn1(self.conv1(x)))
        for layer in self.layers:
            x = layer(x)
        return x


class SpatialSoftmax(nn.Module):
    """robomimic's SpatialSoftmax: 1x1 conv to num_kp maps, softmax over pixels, expected (x, y).

    Output (N, num_kp * 2) laid out [x_0, y_0, x_1, y_1, ...]; x runs over width from -1 (column 0)
    to +1 (last column), y over height likewise (linspace(-1, 1, size)). Temperature 1.
    """

    def __init__(self, in_channels: int, num_kp: int = 32):
        super().__init__()
        self.nets = nn.Conv2d(in_channels, num_kp, kernel_size=1)
        self.num_kp = num_kp

    def forward(self, x):
        feat = self.nets(x)
        n, k, h, w = feat.shape
        attention = F.softmax(feat.reshape(n * k, h * w), dim=-1)
        ys = torch.linspace(-1.0, 1.0, h, device=x.device, dtype=x.dtype)
        xs = torch.linspace(-1.0, 1.0, w, device=x.device, dtype=x.dtype)
        pos_y, pos_x = torch.meshgrid(ys, xs, indexing="ij")
        ex = (attention * pos_x.reshape(1, h * w)).sum(dim=1, keepdim=True)
        ey = (attention * pos_y.reshape(1, h * w)).sum(dim=1, keepdim=True)
        return torch.cat([ex, ey], dim=1).reshape(n, k * 2)


class RgbEncoder(nn.Module):
    """robomimic VisualCore shape: backbone -> SpatialSoftmax -> flatten -> Linear(2*num_kp, dim).

    Input float images (N, 3, crop_h, crop_w) in [0, 1]; a mask expert's input has one more
    channel per mask label (1 where the label is drawn, else 0) after the three colours.
    """

    def __init__(self, widths: Sequence[int] = (16, 32, 64), num_kp: int = 32, feature_dim: int = 64,
                 in_channels: int = 3, hires_factor: int = 0, hires_widths: Sequence[int] = (8, 16, 32)):
        super().__init__()
        self.backbone = ResNetBackbone(widths, in_channels)
        self.hires_factor = hires_factor
        if hires_factor:
            # FPN-style: the high-resolution map (a lighter backbone) through a 1x1 lateral conv,
            # plus the low-resolution map upsampled (nearest) to its size. The lateral starts at
            # zero, so a widened RGB expert first predicts what it did.
            self.hires = ResNetBackbone(hires_widths, 3)
            self.lateral = nn.Conv2d(self.hires.out_channels, self.backbone.out_channels, 1)
            nn.init.zeros_(self.lateral.weight)
            nn.init.zeros_(self.lateral.bias)
        self.pool = SpatialSoftmax(self.backbone.out_channels, num_kp)
        self.fc = nn.Linear(num_kp * 2, feature_dim)
        self.out_dim = feature_dim

    def forward(self, x, hi=None):
        f = self.backbone(x)
        if self.hires_factor:
            f = self.lateral(self.hires(hi)) + F.interpolate(f, scale_factor=self.hires_factor, mode="nearest")
        return self.fc(self.pool(f))


class PointNetEncoder(nn.Module):
    """DP3's PointNetEncoderXYZ: per-point [Linear, LayerNorm, ReLU] x len(channels), max over points,
    then Linear + LayerNorm. Input (N, num_points, 3) world-frame xyz in metres."""

    def __init__(self, channels: Sequence[int] = (64, 128, 256), feature_dim: int = 64):
        super().__init__()
        layers = []
        cin = 3
        for c in channels:
            layers += [nn.Linear(cin, c), nn.LayerNorm(c), nn.ReLU()]
            cin = c
        self.mlp = nn.Sequential(*layers)
        self.final_projection = nn.Sequential(nn.Linear(cin, feature_dim), nn.LayerNorm(feature_dim))
        self.out_dim = feature_dim

    def forward(self, points):
        return self.final_projection(self.mlp(points).max(dim=1).values)


class StateMlp(nn.Module):
    """[Linear, ReLU] for each hidden size but the last, then Linear (DP3's state MLP)."""

    def __init__(self, in_dim: int, sizes: Sequence[int] = (64, 64)):
        super().__init__()
        layers = []
        cin = in_dim
        for i, c in enumerate(sizes):
            layers.append(nn.Linear(cin, c))
            if i < len(sizes) - 1:
                layers.append(nn.ReLU())
            cin = c
        self.net = nn.Sequential(*layers)
        self.out_dim = cin

    def forward(self, x):
        return self.net(x)
