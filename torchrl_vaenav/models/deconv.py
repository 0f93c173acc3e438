"""Transposed convolutions computed as a matmul and ``fold``, or as one strided-phase convolution.

``torch.nn.ConvTranspose2d`` on the CPU is slow at two of the decoder's shapes: its first layer (1024 channels
on a ``1 x 3`` map, where the work is one matrix product) and its last (8 channels to one, where the output is
large). :class:`ConvTranspose2d` keeps the parameters, ``state_dict`` and results (to float rounding) of
``nn.ConvTranspose2d`` and computes the same sum another way:

- ``"fold"``: every input pixel times the weight, ``[N*H*W, C_in] @ [C_in, k_h*k_w*C_out]``, each row an output
  patch, overlap-added into the output by ``torch.nn.functional.fold`` (col2im). One large matrix product,
  fast where the input map is small and the channels many.
- ``"phase"``: output pixels at the same offset modulo the stride are an ordinary convolution of the input with
  one sub-kernel; all ``s_h * s_w`` of them are one ``conv2d`` with ``s_h * s_w * C_out`` output channels,
  interleaved into the output (a pixel shuffle). Kernels not divisible by the stride are zero-padded.
  Fast where the output is large and the channels few.
- ``"native"``: ``torch.nn.functional.conv_transpose2d``.

Timings of each layer: ``docs/benchmarks.md`` ("The VAE's transposed convolutions").
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

METHODS = ("native", "fold", "phase")


def _output_size(size, kernel, stride, padding) -> tuple[int, int]:
    return tuple((n - 1) * s + k - 2 * p for n, k, s, p in zip(size, kernel, stride, padding, strict=True))


def conv_transpose2d_fold(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, stride, padding):
    """``F.conv_transpose2d(x, weight, bias, stride, padding)`` as one matmul and ``F.fold``.

    Args:
        x: ``[N, C_in, H, W]``.
        weight: ``[C_in, C_out, k_h, k_w]`` (``nn.ConvTranspose2d``'s layout), contiguous or channels-last.
        bias: ``[C_out]`` or ``None``.
        stride, padding: pairs of ints.
    """
    n, c_in, h, w = x.shape
    _, c_out, kh, kw = weight.shape
    rows = x.permute(0, 2, 3, 1).reshape(n * h * w, c_in)
    if weight.is_contiguous():  # a view either way: columns ordered (C_out, k_h, k_w) as fold reads them
        cols = (rows @ weight.reshape(c_in, c_out * kh * kw)).reshape(n, h * w, c_out * kh * kw).transpose(1, 2)
    else:  # channels-last weight: columns ordered (k_h, k_w, C_out), reordered on the (small) product
        cols = rows @ weight.permute(0, 2, 3, 1).reshape(c_in, kh * kw * c_out)
        cols = cols.reshape(n, h * w, kh * kw, c_out).permute(0, 3, 2, 1).reshape(n, c_out * kh * kw, h * w)
    out = F.fold(cols, _output_size((h, w), (kh, kw), stride, padding), (kh, kw), stride=stride, padding=padding)
    return out if bias is None else out + bias.view(1, -1, 1, 1)


def conv_transpose2d_phase(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, stride, padding):
    """``F.conv_transpose2d(x, weight, bias, stride, padding)`` as one ``conv2d`` over the stride's phases.

    Output pixel ``(s_h i + a, s_w j + b)`` sums ``x[i - m, j - l] * weight[..., a + s_h m, b + s_w l]``: for each
    phase ``(a, b)`` a correlation of ``x`` (padded by the sub-kernel's size less one) with the flipped
    sub-kernel. Arguments as :func:`conv_transpose2d_fold`.
    """
    n, c_in, h, w = x.shape
    _, c_out, kh, kw = weight.shape
    sh, sw = stride
    extra_h, extra_w = -kh % sh, -kw % sw
    if extra_h or extra_w:  # zero rows/columns at the kernel's end: a few more output pixels, cropped below
        weight = F.pad(weight, (0, extra_w, 0, extra_h))
    mh, mw = (kh + extra_h) // sh, (kw + extra_w) // sw
    phases = weight.reshape(c_in, c_out, mh, sh, mw, sw).permute(1, 3, 5, 0, 2, 4).flip(-2, -1)
    y = F.conv2d(x.contiguous(), phases.reshape(c_out * sh * sw, c_in, mh, mw), padding=(mh - 1, mw - 1))
    ho, wo = y.shape[-2:]
    y = y.reshape(n, c_out, sh, sw, ho, wo).permute(0, 1, 4, 2, 5, 3).reshape(n, c_out, ho * sh, wo * sw)
    oh, ow = _output_size((h, w), (kh, kw), stride, padding)
    y = y[..., padding[0] : padding[0] + oh, padding[1] : padding[1] + ow]
    return y if bias is None else y + bias.view(1, -1, 1, 1)


_FUNCTIONS = {"fold": conv_transpose2d_fold, "phase": conv_transpose2d_phase}


class ConvTranspose2d(nn.ConvTranspose2d):
    """``nn.ConvTranspose2d`` (groups 1, dilation 1, no output padding) computed by ``method``.

    The parameters, their names and the ``state_dict`` are ``nn.ConvTranspose2d``'s, so a checkpoint loads into
    either; the results equal ``nn.ConvTranspose2d``'s to float rounding.

    Args:
        in_channels, out_channels, kernel_size, stride: as ``nn.ConvTranspose2d``.

    Keyword Args:
        padding: as ``nn.ConvTranspose2d`` (default 0).
        method: ``"native"``, ``"fold"`` or ``"phase"`` (module docstring).

    Raises:
        ValueError: an unknown method.

    Examples:
        >>> import torch
        >>> layer = ConvTranspose2d(8, 1, (8, 6), (2, 2), method="phase")
        >>> x = torch.randn(2, 8, 33, 87)
        >>> reference = torch.nn.functional.conv_transpose2d(x, layer.weight, layer.bias, stride=2)
        >>> torch.allclose(layer(x), reference, atol=1e-5)
        True
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size, stride, *, padding=0, method: str = "native"):
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        super().__init__(in_channels, out_channels, kernel_size, stride=stride, padding=padding)
        self.method = method

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.method == "native":
            return super().forward(x)
        return _FUNCTIONS[self.method](x, self.weight, self.bias, self.stride, self.padding)

    def extra_repr(self) -> str:
        return f"{super().extra_repr()}, method={self.method!r}"
