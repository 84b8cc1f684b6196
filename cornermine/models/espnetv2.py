"""ESPNetv2 semantic segmentation (widths s = 1.0, 1.5, 2.0; Cityscapes, 20 outputs).

Paper: Sachin Mehta, Mohammad Rastegari, Linda Shapiro, Hannaneh Hajishirzi,
"ESPNetv2: A Light-weight, Power Efficient, and General Purpose Convolutional
Neural Network", CVPR 2019, https://arxiv.org/abs/1811.11431.

Origin of the weights: the public checkpoint
``model/segmentation/model_zoo/espnetv2/espnetv2_s_2.0_city_1024x512.pth`` of
github.com/sacmehta/EdgeNets (MIT licence, Copyright (c) 2021 Sachin Mehta),
trained on Cityscapes (whose terms allow non-commercial use only).

This file was written from the architecture fact sheet that ships with the
project's test material; it contains no code from EdgeNets. Module and
attribute names reproduce the checkpoint's key names exactly, so the
checkpoint loads with ``load_state_dict(strict=True)``.

Input: (N, 3, H, W) float32, RGB / 255, ImageNet mean/std normalised, H and W
multiples of 16. Output: (N, 20, H, W) raw logits (no softmax) in Cityscapes
trainId order; channel 19 is "background" (void).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

# Encoder channels of levels 1-4 per width s: the first four of the ESPNetv2 classifier's
# channel list at that width (read off the EdgeNets Cityscapes checkpoints' tensor shapes).
# Everything else below, the decoder included, is the same at every width.
ENC_CHANNELS_BY_WIDTH: dict[float, tuple[int, int, int, int]] = {
    1.0: (32, 64, 128, 256),
    1.5: (32, 96, 192, 384),
    2.0: (32, 128, 256, 512),
}
DEFAULT_WIDTH = 2.0
DEC_CHANNELS = (64, 48, 32, 20)
PYRAMID_SCALES = (2.0, 1.5, 1.0, 0.5, 0.1)
PYRAMID_WIDTH = 10
NUM_OUTPUTS = 20
SIZE_MULTIPLE = 16


def _up(x: torch.Tensor, hw: tuple[int, int]) -> torch.Tensor:
    """Bilinear resize to ``hw`` = (h, w) with align_corners=True (every resize in ESPNetv2)."""
    return F.interpolate(x, size=hw, mode="bilinear", align_corners=True)


def _avg3s2(x: torch.Tensor) -> torch.Tensor:
    """3x3 average pool, stride 2, pad 1, count_include_pad: length L -> ceil(L/2)."""
    return F.avg_pool2d(x, 3, stride=2, padding=1)


# --- backbone blocks: names conv / bn / act ---------------------------------------------


class CBR(nn.Module):
    """conv -> BN -> PReLU (per-channel slope), same-style zero padding, no conv bias."""

    def __init__(self, c_in: int, c_out: int, k: int, stride: int = 1, groups: int = 1) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, k, stride, (k - 1) // 2, groups=groups, bias=False)
        self.bn = nn.BatchNorm2d(c_out)
        self.act = nn.PReLU(c_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(self.conv(x)))


class CB(nn.Module):
    """conv -> BN, no activation."""

    def __init__(self, c_in: int, c_out: int, k: int, groups: int = 1) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, k, 1, (k - 1) // 2, groups=groups, bias=False)
        self.bn = nn.BatchNorm2d(c_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.bn(self.conv(x))


class BR(nn.Module):
    """BN -> PReLU."""

    def __init__(self, c: int) -> None:
        super().__init__()
        self.bn = nn.BatchNorm2d(c)
        self.act = nn.PReLU(c)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(x))


class DilatedDW(nn.Module):
    """Depthwise dilated 3x3 conv only (padding = dilation)."""

    def __init__(self, c: int, dilation: int, stride: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c, c, 3, stride, dilation, dilation=dilation, groups=c, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(x)


class EESP(nn.Module):
    """Extremely efficient spatial pyramid unit with K = 4 branches.

    Stride 1: (N, C, h, w) -> (N, C, h, w), residual + PReLU.
    Stride 2: (N, C_in, h, w) -> (N, C_out, ceil(h/2), ceil(w/2)); returns the BN output of
    ``conv_1x1_exp`` (``module_act`` exists only for strict loading).
    """

    def __init__(self, c_in: int, c_out: int, stride: int, dilations: tuple[int, ...]) -> None:
        super().__init__()
        n = c_out // 4
        self.stride = stride
        self.proj_1x1 = CBR(c_in, n, 1, groups=4)
        self.spp_dw = nn.ModuleList(DilatedDW(n, d, stride) for d in dilations)
        self.conv_1x1_exp = CB(c_out, c_out, 1, groups=4)
        self.br_after_cat = BR(c_out)
        self.module_act = nn.PReLU(c_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        p = self.proj_1x1(x)
        fused = [self.spp_dw[0](p)]
        for branch in self.spp_dw[1:]:
            fused.append(fused[-1] + branch(p))  # hierarchical feature fusion
        y = self.conv_1x1_exp(self.br_after_cat(torch.cat(fused, 1)))
        if self.stride == 2:
            return y
        return self.module_act(y + x)


class Downsampler(nn.Module):
    """Strided EESP beside a 3x3/2 average pool, plus input reinforcement from the image.

    x: (N, C_in, h, w); image: (N, 3, H, W) network input. Returns (N, C_out, ceil(h/2), ceil(w/2)).
    """

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.eesp = EESP(c_in, c_out - c_in, 2, (1, 2, 3, 4))
        self.inp_reinf = nn.Sequential(CBR(3, 3, 3), CB(3, c_out, 1))
        self.act = nn.PReLU(c_out)

    def forward(self, x: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
        a = _avg3s2(x)
        y = torch.cat([a, self.eesp(x)], 1)
        r = image
        while r.shape[-2] > a.shape[-2]:
            r = _avg3s2(r)
        return self.act(y + self.inp_reinf(r))


def encoder_channels(width: float) -> tuple[int, int, int, int]:
    """The channels of encoder levels 1-4 at width ``width`` (s); ValueError for a width
    without a known channel list."""
    try:
        return ENC_CHANNELS_BY_WIDTH[float(width)]
    except KeyError:
        known = ", ".join(f"{w:g}" for w in ENC_CHANNELS_BY_WIDTH)
        raise ValueError(f"ESPNetv2 width s = {width:g} is not one of {known}") from None


class ESPNetv2Encoder(nn.Module):
    """Levels 1-4 of the ESPNetv2 classifier at width ``width`` (level 5 and the head are absent)."""

    def __init__(self, width: float = DEFAULT_WIDTH) -> None:
        super().__init__()
        c1, c2, c3, c4 = encoder_channels(width)
        self.level1 = CBR(3, c1, 3, stride=2)
        self.level2_0 = Downsampler(c1, c2)
        self.level3_0 = Downsampler(c2, c3)
        self.level3 = nn.ModuleList(EESP(c3, c3, 1, (1, 2, 3, 4)) for _ in range(3))
        self.level4_0 = Downsampler(c3, c4)
        self.level4 = nn.ModuleList(EESP(c4, c4, 1, (1, 1, 2, 3)) for _ in range(7))


# --- decoder blocks: names cbr.0/1/2 and br.0/1 -----------------------------------------


class CBRSeq(nn.Module):
    """conv -> BN -> PReLU held as ``cbr`` = Sequential(conv, bn, prelu)."""

    def __init__(self, c_in: int, c_out: int, k: int, groups: int = 1) -> None:
        super().__init__()
        self.cbr = nn.Sequential(
            nn.Conv2d(c_in, c_out, k, 1, (k - 1) // 2, groups=groups, bias=False),
            nn.BatchNorm2d(c_out),
            nn.PReLU(c_out),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.cbr(x)


class BRSeq(nn.Module):
    """BN -> PReLU held as ``br`` = Sequential(bn, prelu)."""

    def __init__(self, c: int) -> None:
        super().__init__()
        self.br = nn.Sequential(nn.BatchNorm2d(c), nn.PReLU(c))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.br(x)


class ChannelShuffle(nn.Module):
    """(N, g*c, h, w): view channels as (g, c), transpose to (c, g), flatten."""

    def __init__(self, groups: int) -> None:
        super().__init__()
        self.groups = groups

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, c, h, w = x.shape
        x = x.view(n, self.groups, c // self.groups, h, w).transpose(1, 2)
        return x.reshape(n, c, h, w)


class PyramidBlock(nn.Module):
    """Efficient pyramid pooling: (N, C_in, h, w) -> (N, C_out, h, w).

    Five depthwise 3x3 branches at scales 2.0, 1.5, 1.0, 0.5, 0.1 of the projected map
    (each side at least 5), merged after a 5-group channel shuffle.
    """

    def __init__(self, c_in: int, c_out: int, last: bool) -> None:
        super().__init__()
        p, k = PYRAMID_WIDTH, len(PYRAMID_SCALES)
        self.projection_layer = CBRSeq(c_in, p, 1)
        self.stages = nn.ModuleList(
            nn.Conv2d(p, p, 3, 1, 1, groups=p, bias=False) for _ in PYRAMID_SCALES
        )
        self.merge_layer = nn.Sequential(
            BRSeq(p * k),
            ChannelShuffle(k),
            CBRSeq(p * k, p, 3, groups=p),
            nn.Conv2d(p, c_out, 1, bias=last),
        )
        self.br = None if last else BRSeq(c_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = self.projection_layer(x)
        h, w = z.shape[-2:]
        branches = []
        for s, stage in zip(PYRAMID_SCALES, self.stages):
            hw_s = (max(math.ceil(h * s), 5), max(math.ceil(w * s), 5))
            if s > 1.0:
                t = F.adaptive_avg_pool2d(stage(_up(z, hw_s)), (h, w))
            elif s < 1.0:
                t = _up(stage(F.adaptive_avg_pool2d(z, hw_s)), (h, w))
            else:
                t = stage(z)
            branches.append(t)
        y = self.merge_layer(torch.cat(branches, 1))
        return y if self.br is None else self.br(y)


class GatedMerge(nn.Module):
    """Encoder skip projection (N, C_in, h, w) -> (N, C_out, h, w), gated by a GAP-sigmoid weight."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.wt_layer = nn.Sequential(
            nn.AdaptiveAvgPool2d(1), nn.Conv2d(c_in, c_out, 1, bias=False), nn.Sigmoid()
        )
        self.expansion_layer = CBRSeq(c_in, c_out, 3, groups=math.gcd(c_in, c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.expansion_layer(x) * self.wt_layer(x)


# --- the model ---------------------------------------------------------------------------


class ESPNetv2Seg(nn.Module):
    """ESPNetv2 segmentation network at width ``width`` (s = 1.0, 1.5 or 2.0), 20 outputs.

    forward: (N, 3, H, W) float normalised RGB, H and W multiples of 16 ->
    (N, 20, H, W) logits at full input resolution.
    """

    size_multiple = SIZE_MULTIPLE
    num_outputs = NUM_OUTPUTS

    def __init__(self, width: float = DEFAULT_WIDTH) -> None:
        super().__init__()
        c1, c2, c3, c4 = encoder_channels(width)
        d1, d2, d3, d4 = DEC_CHANNELS
        self.width = float(width)
        self.base_net = ESPNetv2Encoder(width)
        self.bu_dec_l1 = PyramidBlock(c4, d1, last=False)
        self.merge_enc_dec_l2 = GatedMerge(c3, d1)
        self.bu_br_l2 = nn.Sequential(nn.BatchNorm2d(d1), nn.PReLU(d1))
        self.bu_dec_l2 = PyramidBlock(d1, d2, last=False)
        self.merge_enc_dec_l3 = GatedMerge(c2, d2)
        self.bu_br_l3 = nn.Sequential(nn.BatchNorm2d(d2), nn.PReLU(d2))
        self.bu_dec_l3 = PyramidBlock(d2, d3, last=False)
        self.merge_enc_dec_l4 = GatedMerge(c1, d3)
        self.bu_br_l4 = nn.Sequential(nn.BatchNorm2d(d3), nn.PReLU(d3))
        self.bu_dec_l4 = PyramidBlock(d3, d4, last=True)

    def forward_stages(self, x: torch.Tensor, full_resolution: bool = True) -> dict[str, torch.Tensor]:
        """All intermediate outputs, keyed as in the reference vectors (``enc_l1`` ... ``logits``);
        without ``full_resolution`` the last decoder output ``dec_l4`` (half the input's sides)
        is the end, and there is no ``logits``."""
        h, w = x.shape[-2:]
        if h % SIZE_MULTIPLE or w % SIZE_MULTIPLE:
            raise ValueError(f"ESPNetv2 input sides must be multiples of 16, got {w}x{h}")
        enc = self.base_net
        s: dict[str, torch.Tensor] = {}
        s["enc_l1"] = e1 = enc.level1(x)
        s["enc_l2"] = e2 = enc.level2_0(e1, x)
        s["enc_l3_0"] = e3 = enc.level3_0(e2, x)
        for unit in enc.level3:
            e3 = unit(e3)
        s["enc_l3"] = e3
        s["enc_l4_0"] = e4 = enc.level4_0(e3, x)
        for unit in enc.level4:
            e4 = unit(e4)
        s["enc_l4"] = e4
        s["dec_l1"] = d = self.bu_dec_l1(e4)
        steps = (
            ("2", e3, self.merge_enc_dec_l2, self.bu_br_l2, self.bu_dec_l2),
            ("3", e2, self.merge_enc_dec_l3, self.bu_br_l3, self.bu_dec_l3),
            ("4", e1, self.merge_enc_dec_l4, self.bu_br_l4, self.bu_dec_l4),
        )
        for k, skip, merge, br, dec in steps:
            s[f"merge_l{k}"] = m = merge(skip)
            d = dec(br(m + _up(d, (2 * d.shape[-2], 2 * d.shape[-1]))))
            s[f"dec_l{k}"] = d
        if full_resolution:
            s["logits"] = _up(d, (h, w))
        return s

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.forward_stages(x)["logits"]


class NativeResolution(nn.Module):
    """ESPNetv2's logits at its own output resolution, half the input's sides, before the
    final upsampling, so that the caller resizes once, to the size it needs (the analysis
    size), instead of up to the input size and then down again. The caller upsamples as the
    network does (bilinear, align_corners=True: :data:`UPSAMPLE_ALIGN_CORNERS`)."""

    output_stride = 2

    def __init__(self, net: ESPNetv2Seg) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net.forward_stages(x, full_resolution=False)["dec_l4"]


UPSAMPLE_ALIGN_CORNERS = True  # every resize inside ESPNetv2 (see _up)

# The level handed over for the feature-space prediction error (cornermine.cues.features):
# the encoder's output at 1/8 of the input (256 channels), before the decoder mixes in the
# class scores. On 22 frame pairs of the shipped clips at 512x256 it separated road users
# carried 12 px off their flow from the noise of normal frames best of the 1/8 and 1/16
# levels (3.3x the noise, vs 3.0 merge_l2, 2.4 dec_l2, 1.8 enc_l4, 1.6 dec_l1).
FEATURE_LEVEL = "enc_l3"


class WithFeatures(nn.Module):
    """ESPNetv2's logits and one level of its features from the same forward pass.

    forward: (N, 3, H, W) -> ((N, 20, H, W) logits, or (N, 20, H/2, W/2) with ``native``
    as :class:`NativeResolution`; (N, C, h, w) features of ``level``, a key of
    :meth:`ESPNetv2Seg.forward_stages`).
    """

    def __init__(self, net: ESPNetv2Seg, level: str = FEATURE_LEVEL, native: bool = False) -> None:
        super().__init__()
        self.net, self.level, self.native = net, level, native

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        s = self.net.forward_stages(x, full_resolution=not self.native)
        return s["dec_l4" if self.native else "logits"], s[self.level]


def espnetv2_city(width: float = DEFAULT_WIDTH) -> ESPNetv2Seg:
    """The 20-output Cityscapes network at width ``width`` (a model card names the width of
    its weights: ``registry.MODELS['espnetv2_s2.city']`` is s = 2.0)."""
    return ESPNetv2Seg(width)


def espnetv2_s2_city() -> ESPNetv2Seg:
    """The s = 2.0, 20-output Cityscapes variant (weights: ``registry.MODELS['espnetv2_s2.city']``)."""
    return espnetv2_city(2.0)
