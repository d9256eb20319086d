"""Residual pathway convolutions: translation equivariance softened by a fully connected path.

Each :class:`RPPConv` is ``conv(x) + reshape(Linear(flatten(x)))``: the convolution is the
equivariant (translation-equivariant) path with prior ``N(0, equiv_prior_var)``, the fully
connected layer between the same flattened feature maps is the free path with prior
``N(0, basic_prior_var)``. The original code (``rpp_conv.py``) trained these with
``conv_wd * |conv params|^2 + basic_wd * |linear params|^2`` including the biases: use
``prior_penalty(include_bias=True)`` and :func:`rpp.nn.priors.wd_from_prior_var` to reproduce it.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import nn

from .priors import DEFAULT_BASIC_PRIOR_VAR, DEFAULT_EQUIV_PRIOR_VAR, PriorGroups, PriorLayer, prior_penalty

__all__ = ["RPPConv", "RPPConvNet", "ConvNet"]


def _pair(v: int | tuple[int, int]) -> tuple[int, int]:
    return (int(v), int(v)) if isinstance(v, int) else (int(v[0]), int(v[1]))


class RPPConv(PriorLayer, nn.Module):
    r"""``conv(x) + reshape(Linear(flatten(x)))``, a convolution with a fully connected residual path.

    Args:
        in_channels, out_channels, kernel_size, stride: as :class:`torch.nn.Conv2d`; padding is
            ``kernel_size // 2`` ("same" for odd kernels at stride 1).
        image_size: input height and width (int or pair), fixed because the free path is dense.
        bias: learn biases on both paths.
        equiv_prior_var: prior variance of the convolution's parameters (``None``: flat).
        basic_prior_var: prior variance of the fully connected path (``None``: flat).
        conv, linear: disable either path (``conv=False, linear=False`` is an error).
        basic_init_scale: the fully connected path starts at this multiple of the default
            :class:`torch.nn.Linear` initialisation (1, as the original code).

    Shape:
        - Input: ``(N, in_channels, H, W)`` with ``(H, W) = image_size``
        - Output: ``(N, out_channels, H_out, W_out)``, ``H_out = floor((H + 2*(k//2) - k) / stride) + 1``

    Examples::

        >>> layer = RPPConv(3, 16, 3, image_size=32)
        >>> layer(torch.randn(2, 3, 32, 32)).shape
        torch.Size([2, 16, 32, 32])
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, image_size: int | tuple[int, int],
                 stride: int = 1, bias: bool = True, equiv_prior_var: float | None = DEFAULT_EQUIV_PRIOR_VAR,
                 basic_prior_var: float | None = DEFAULT_BASIC_PRIOR_VAR, conv: bool = True, linear: bool = True,
                 basic_init_scale: float = 1.0, device: torch.device | str | None = None,
                 dtype: torch.dtype | None = None) -> None:
        super().__init__()
        if not (conv or linear):
            raise ValueError("RPPConv needs at least one of the conv and linear paths")
        factory = {"device": device, "dtype": dtype}
        self.in_channels, self.out_channels = in_channels, out_channels
        self.kernel_size, self.stride = int(kernel_size), int(stride)
        self.image_size = _pair(image_size)
        pad = self.kernel_size // 2
        h, w = self.image_size
        self.out_size = ((h + 2 * pad - self.kernel_size) // self.stride + 1,
                         (w + 2 * pad - self.kernel_size) // self.stride + 1)
        self.equiv_prior_var, self.basic_prior_var = equiv_prior_var, basic_prior_var
        self.basic_init_scale = basic_init_scale
        self.conv = (nn.Conv2d(in_channels, out_channels, self.kernel_size, stride=self.stride, padding=pad,
                               bias=bias, **factory) if conv else None)
        n_in = in_channels * h * w
        n_out = out_channels * self.out_size[0] * self.out_size[1]
        self.linear = nn.Linear(n_in, n_out, bias=bias, **factory) if linear else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        if self.conv is not None:
            self.conv.reset_parameters()
        if self.linear is not None:
            self.linear.reset_parameters()
            with torch.no_grad():
                for p in self.linear.parameters():
                    p.mul_(self.basic_init_scale)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n = x.shape[0]
        out = None
        if self.conv is not None:
            out = self.conv(x)
        if self.linear is not None:
            lin = self.linear(x.reshape(n, -1)).view(n, self.out_channels, *self.out_size)
            out = lin if out is None else out + lin
        return out

    def own_prior_groups(self, include_bias: bool = True) -> PriorGroups:
        """This module's parameters under a prior, as ``(variance, tensors)`` groups."""
        def params(m: nn.Module | None) -> list[torch.Tensor]:
            if m is None:
                return []
            return [m.weight] + ([m.bias] if include_bias and m.bias is not None else [])

        return [(self.equiv_prior_var, params(self.conv)), (self.basic_prior_var, params(self.linear))]

    def extra_repr(self) -> str:
        return (f"image_size={self.image_size}, out_size={self.out_size}, equiv_prior_var={self.equiv_prior_var}, "
                f"basic_prior_var={self.basic_prior_var}")


class RPPConvNet(nn.Module):
    r"""Small CIFAR-shaped network of RPP convolution blocks (the original ``RPP_D_Conv``).

    Eight blocks ``RPPConv -> BatchNorm2d -> ReLU`` with channels ``alpha, 2a, 2a, 4a, 4a, 8a, 8a, 16a``
    and stride 2 in every second block, then ``Linear(16a * (H/16) * (W/16), 64a) -> ReLU ->
    Linear(64a, num_classes)`` (logits; the original also applied a ReLU to the logits, not kept).

    Args:
        in_channels: image channels.
        num_classes: number of outputs.
        image_size: input height and width (divisible by 16).
        alpha: width multiplier.
        mode: ``"rpp"`` (conv + fully connected paths), ``"conv"`` (convolutions only) or
            ``"fc"`` (fully connected only).
        equiv_prior_var, basic_prior_var, basic_init_scale: as :class:`RPPConv`.

    Shape:
        - Input: ``(N, in_channels, H, W)``
        - Output: ``(N, num_classes)``

    Examples::

        >>> net = RPPConvNet(alpha=2)
        >>> net(torch.randn(4, 3, 32, 32)).shape
        torch.Size([4, 10])
    """

    def __init__(self, in_channels: int = 3, num_classes: int = 10, image_size: int | tuple[int, int] = 32,
                 alpha: int = 8, mode: Literal["rpp", "conv", "fc"] = "rpp",
                 equiv_prior_var: float | None = DEFAULT_EQUIV_PRIOR_VAR,
                 basic_prior_var: float | None = DEFAULT_BASIC_PRIOR_VAR, basic_init_scale: float = 1.0,
                 device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> None:
        super().__init__()
        if mode not in ("rpp", "conv", "fc"):
            raise ValueError(f"mode must be 'rpp', 'conv' or 'fc', got {mode!r}")
        h, w = _pair(image_size)
        if h % 16 or w % 16:
            raise ValueError("image_size must be divisible by 16")
        self.mode = mode
        chs = [in_channels] + [alpha * m for m in (1, 2, 2, 4, 4, 8, 8, 16)]
        strides = [1, 2] * 4
        blocks: list[nn.Module] = []
        for cin, cout, s in zip(chs, chs[1:], strides):
            layer = RPPConv(cin, cout, 3, (h, w), stride=s, equiv_prior_var=equiv_prior_var,
                            basic_prior_var=basic_prior_var, conv=mode != "fc", linear=mode != "conv",
                            basic_init_scale=basic_init_scale, device=device, dtype=dtype)
            blocks += [layer, nn.BatchNorm2d(cout, device=device, dtype=dtype), nn.ReLU()]
            h, w = layer.out_size
        self.features = nn.Sequential(*blocks)
        self.head = nn.Sequential(nn.Flatten(), nn.Linear(chs[-1] * h * w, 64 * alpha, device=device, dtype=dtype),
                                  nn.ReLU(), nn.Linear(64 * alpha, num_classes, device=device, dtype=dtype))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))

    def prior_penalty(self, include_bias: bool = True) -> torch.Tensor | float:
        """Priors of the RPP convolution blocks (batch norm and the head: flat)."""
        return prior_penalty(self, include_bias=include_bias)


class ConvNet(RPPConvNet):
    """:class:`RPPConvNet` with the convolution paths only (``mode="conv"``)."""

    def __init__(self, in_channels: int = 3, num_classes: int = 10, image_size: int | tuple[int, int] = 32,
                 alpha: int = 8, **kw) -> None:
        super().__init__(in_channels, num_classes, image_size, alpha, mode="conv", **kw)
