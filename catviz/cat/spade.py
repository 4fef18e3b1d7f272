"""SPADE normalisation and the SPADE residual block (paper eq. 5).

Follows NVlabs/SPADE ``models/networks/normalization.py`` and ``architecture.py``:
a parameter-free BatchNorm, then a per-pixel scale and shift predicted from the
condition map by a small shared conv + two 3x3 convs. The condition map is resized to
the feature's resolution (:func:`resize_condition`). NVlabs uses nearest because its
conditions are one-hot label maps; ours is a soft probability map, so downsampling
averages (``area``) instead of picking every 16th pixel.

Shapes use PyTorch's NCHW: ``x`` (B, C_x, h, w), ``cond`` (B, C_s, H_s, W_s).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def resize_condition(cond: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """(B, C, H, W) -> (B, C, *size): area average when shrinking, nearest when growing.

    Both are per-channel convex combinations, so a map that sums to 1 over channels
    still does, and per-channel scaling commutes with the resize.
    """
    if tuple(cond.shape[-2:]) == tuple(size):
        return cond
    shrink = size[0] <= cond.shape[-2] and size[1] <= cond.shape[-1]
    return F.interpolate(cond, size=size, mode="area" if shrink else "nearest")


class SPADE(nn.Module):
    """``gamma(cond) * BN(x) + beta(cond)`` with the condition resized to ``x``.

    ``gamma`` is applied as ``1 + gamma`` (as NVlabs does) so a freshly initialised layer
    starts close to plain normalisation.
    """

    def __init__(self, norm_nc: int, label_nc: int, hidden: int = 128) -> None:
        super().__init__()
        # affine=False: the scale and shift come from the condition, not from BN itself.
        self.param_free_norm = nn.BatchNorm2d(norm_nc, affine=False)
        self.mlp_shared = nn.Sequential(nn.Conv2d(label_nc, hidden, 3, padding=1), nn.ReLU())
        self.mlp_gamma = nn.Conv2d(hidden, norm_nc, 3, padding=1)
        self.mlp_beta = nn.Conv2d(hidden, norm_nc, 3, padding=1)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        cond = resize_condition(cond, (x.shape[-2], x.shape[-1]))
        actv = self.mlp_shared(cond)
        if not (self.training or torch.is_grad_enabled()):
            return self._frozen(x, actv)
        normalized = self.param_free_norm(x)
        return normalized * (1 + self.mlp_gamma(actv)) + self.mlp_beta(actv)

    def _frozen(self, x: torch.Tensor, actv: torch.Tensor) -> torch.Tensor:
        """Inference: the same value as :meth:`forward` (to float rounding, ~1e-7) in one
        conv and two passes over x instead of two convs and five passes.

        In eval mode the norm is (x - mean) * s per channel, with s = 1 / sqrt(var + eps).
        So ``normalized * (1 + gamma) + beta = (x - mean) * g + beta`` with g the gamma
        conv with its weights and bias times s and s added to its bias; g and beta come
        out of one conv with both weight sets stacked (one pass over actv, and oneDNN runs
        a 2C-channel conv faster than two C-channel ones), and one ``addcmul`` combines
        them. A replay spends most of its CPU in the decoder's SPADEs at 112 x 112.
        """
        bn = self.param_free_norm
        assert bn.running_mean is not None and bn.running_var is not None  # affine=False BN
        s = torch.rsqrt(bn.running_var + bn.eps)
        g, b = self.mlp_gamma, self.mlp_beta
        assert g.bias is not None and b.bias is not None
        weight = torch.cat([g.weight * s[:, None, None, None], b.weight])
        bias = torch.cat([(g.bias + 1) * s, b.bias])
        if actv.is_contiguous(memory_format=torch.channels_last):
            weight = weight.contiguous(memory_format=torch.channels_last)
        gb = F.conv2d(actv, weight.to(actv.dtype), bias.to(actv.dtype), padding=g.padding)
        n = x.shape[1]
        centred = x - bn.running_mean.to(x.dtype)[:, None, None]
        return torch.addcmul(gb[:, n:], centred, gb[:, :n])


class GlobalModulation(nn.Module):
    """Ablation "global": one gamma, beta per channel from the spatially pooled condition.

    Same form as :class:`SPADE` but the condition is averaged over the image first, so
    the modulation cannot vary across pixels.
    """

    def __init__(self, norm_nc: int, label_nc: int, hidden: int = 128) -> None:
        super().__init__()
        self.param_free_norm = nn.BatchNorm2d(norm_nc, affine=False)
        self.mlp_shared = nn.Sequential(nn.Linear(label_nc, hidden), nn.ReLU())
        self.mlp_gamma = nn.Linear(hidden, norm_nc)
        self.mlp_beta = nn.Linear(hidden, norm_nc)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        actv = self.mlp_shared(cond.mean(dim=(-2, -1)))  # (B, hidden)
        gamma = self.mlp_gamma(actv)[..., None, None]
        beta = self.mlp_beta(actv)[..., None, None]
        return self.param_free_norm(x) * (1 + gamma) + beta


class PlainNorm(nn.Module):
    """Ablation "concat": ordinary affine BatchNorm; the condition is ignored here."""

    def __init__(self, norm_nc: int, label_nc: int, hidden: int = 128) -> None:
        super().__init__()
        del label_nc, hidden  # same signature as SPADE so the block can swap it in
        self.norm = nn.BatchNorm2d(norm_nc, affine=True)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        return self.norm(x)


NORMS: dict[str, type[nn.Module]] = {"spade": SPADE, "global": GlobalModulation, "plain": PlainNorm}


class SPADEResnetBlock(nn.Module):
    """NVlabs' SPADE residual block: two SPADE-LeakyReLU-conv stages and a shortcut.

    ``fin`` -> ``fout`` channels at unchanged resolution; ``fmiddle = min(fin, fout)``.
    The shortcut is a 1x1 conv behind its own normalisation when ``fin != fout``.
    ``norm`` picks the normalisation: ``"spade"`` (the paper), or the ablations'
    ``"global"`` and ``"plain"`` (see :data:`NORMS`).
    """

    def __init__(
        self, fin: int, fout: int, label_nc: int, hidden: int = 128, norm: str = "spade"
    ) -> None:
        super().__init__()
        norm_cls = NORMS[norm]
        self.learned_shortcut = fin != fout
        fmiddle = min(fin, fout)
        self.conv_0 = nn.Conv2d(fin, fmiddle, 3, padding=1)
        self.conv_1 = nn.Conv2d(fmiddle, fout, 3, padding=1)
        self.norm_0 = norm_cls(fin, label_nc, hidden)
        self.norm_1 = norm_cls(fmiddle, label_nc, hidden)
        if self.learned_shortcut:
            self.conv_s = nn.Conv2d(fin, fout, 1, bias=False)
            self.norm_s = norm_cls(fin, label_nc, hidden)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        # inference: activations and the sum in place, on tensors made here (no
        # allocation and first touch of a fresh map per op)
        frozen = not (self.training or torch.is_grad_enabled())
        x_s = self.conv_s(self.norm_s(x, cond)) if self.learned_shortcut else x
        dx = self.conv_0(F.leaky_relu(self.norm_0(x, cond), 0.2, inplace=frozen))
        dx = self.conv_1(F.leaky_relu(self.norm_1(dx, cond), 0.2, inplace=frozen))
        return dx.add_(x_s) if frozen else x_s + dx
