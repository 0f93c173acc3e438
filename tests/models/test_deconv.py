"""The transposed convolutions computed as matmul + fold and as one phase convolution equal torch's."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from torchrl_vaenav.models import ConvVAE
from torchrl_vaenav.models.deconv import ConvTranspose2d, conv_transpose2d_fold, conv_transpose2d_phase
from torchrl_vaenav.models.vae import DECODER_KERNELS, DECODER_METHODS, DECODER_PADDING, DECODER_STRIDES

# (in, out, kernel, stride, padding, input [H, W]): the decoder's four layers, then shapes that exercise the
# kernel not divisible by the stride, padding in both dimensions and a square stride of 3
SHAPES = [
    (1024, 64, (5, 7), (2, 2), (0, 0), (1, 3)),
    (64, 16, (6, 8), (2, 2), (0, 0), (5, 11)),
    (16, 8, (7, 8), (2, 3), (0, 1), (14, 28)),
    (8, 1, (8, 6), (2, 2), (0, 0), (33, 87)),
    (3, 5, (3, 5), (3, 3), (1, 2), (4, 6)),
    (4, 2, (2, 2), (1, 1), (0, 0), (3, 3)),
]
FUNCTIONS = {"fold": conv_transpose2d_fold, "phase": conv_transpose2d_phase}


def _case(c_in, c_out, kernel, hw, memory_format):
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, c_in, *hw, generator=g, dtype=torch.float64)
    w = torch.randn(c_in, c_out, *kernel, generator=g, dtype=torch.float64)
    b = torch.randn(c_out, generator=g, dtype=torch.float64)
    x, w = (t.contiguous(memory_format=memory_format) for t in (x, w))
    return tuple(t.requires_grad_(True) for t in (x, w, b))


def _value_and_grads(fn, x, w, b, stride, padding):
    out = fn(x, w, b, stride, padding)
    probe = torch.randn(out.shape, generator=torch.Generator().manual_seed(1), dtype=out.dtype)
    grads = torch.autograd.grad((out * probe).sum(), (x, w, b))
    return out, grads


@pytest.mark.parametrize("method", sorted(FUNCTIONS))
@pytest.mark.parametrize("memory_format", [torch.contiguous_format, torch.channels_last], ids=["nchw", "nhwc"])
@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: f"{s[0]}-{s[1]}-k{s[2]}-s{s[3]}-p{s[4]}")
def test_each_method_equals_torch_conv_transpose2d_and_its_gradients(method, memory_format, shape):
    # in float64, so that the comparison is of the sums computed, not of float32's rounding in either order
    c_in, c_out, kernel, stride, padding, hw = shape
    x, w, b = _case(c_in, c_out, kernel, hw, memory_format)
    ref, ref_grads = _value_and_grads(
        lambda x, w, b, s, p: F.conv_transpose2d(x, w, b, stride=s, padding=p), x, w, b, stride, padding
    )
    out, grads = _value_and_grads(FUNCTIONS[method], x, w, b, stride, padding)
    assert out.shape == ref.shape
    torch.testing.assert_close(out, ref, atol=1e-9, rtol=1e-9)
    for name, got, want in zip(("input", "weight", "bias"), grads, ref_grads, strict=True):
        torch.testing.assert_close(got, want, atol=1e-9, rtol=1e-9, msg=f"gradient of {name}")


def test_the_layer_keeps_nn_conv_transpose2ds_parameters_and_loads_its_state_dict():
    reference = nn.ConvTranspose2d(16, 8, (7, 8), stride=(2, 3), padding=(0, 1))
    layer = ConvTranspose2d(16, 8, (7, 8), (2, 3), padding=(0, 1), method="phase")
    assert list(layer.state_dict()) == list(reference.state_dict())
    layer.load_state_dict(reference.state_dict())
    x = torch.randn(2, 16, 14, 28)
    torch.testing.assert_close(layer(x), reference(x), atol=1e-5, rtol=1e-5)
    assert "method='phase'" in repr(layer)


def test_an_unknown_method_is_refused_with_the_accepted_ones():
    with pytest.raises(ValueError, match=r"method must be one of \('native', 'fold', 'phase'\), got 'im2col'"):
        ConvTranspose2d(4, 2, 3, 1, method="im2col")


@pytest.mark.parametrize("channels_last", [True, False])
def test_the_decoder_computes_what_torchs_transposed_convolutions_compute(channels_last):
    vae = ConvVAE(channels_last=channels_last)
    layers = [m for m in vae.decoder.deconvs if isinstance(m, nn.ConvTranspose2d)]
    assert [m.method for m in layers] == list(DECODER_METHODS)
    assert [(m.kernel_size, m.stride, m.padding) for m in layers] == list(
        zip(DECODER_KERNELS, DECODER_STRIDES, DECODER_PADDING, strict=True)
    )
    latent = torch.randn(3, vae.latent_dim)
    with torch.no_grad():
        fast = vae.decoder(latent)
        for m in layers:
            m.method = "native"
        native = vae.decoder(latent)
    torch.testing.assert_close(fast, native, atol=1e-6, rtol=1e-5)
