import pytest
import torch

from torchrl_vaenav.models import ConvVAE


@pytest.fixture(scope="module")
def vae():
    torch.manual_seed(0)
    return ConvVAE()


def test_shapes_land_exactly_on_72_by_178(vae):
    pixels = torch.randint(0, 256, (5, 3, 72, 178), dtype=torch.uint8)
    depth, mean, log_variance = vae(pixels)
    assert depth.shape == (5, 1, 72, 178)
    assert mean.shape == log_variance.shape == (5, 32)
    assert 0 <= depth.min() and depth.max() <= 1


def test_any_leading_dims_and_float_input(vae):
    pixels = torch.rand(2, 3, 3, 72, 178)
    depth, mean, _ = vae(pixels, sample=False)
    assert depth.shape == (2, 3, 1, 72, 178) and mean.shape == (2, 3, 32)
    single = torch.rand(3, 72, 178)
    assert vae.encode(single).shape == (32,)


def test_uint8_is_scaled_by_255(vae):
    pixels = torch.randint(0, 256, (2, 3, 72, 178), dtype=torch.uint8)
    assert torch.allclose(vae.encode(pixels), vae.encode(pixels.float() / 255), atol=1e-5)


def test_encode_builds_no_graph(vae):
    assert not vae.encode(torch.rand(1, 3, 72, 178)).requires_grad


@pytest.mark.parametrize(
    ("pixels", "match"),
    [
        (torch.zeros(2, 72, 178, 3, dtype=torch.uint8), "channels last \\(HWC\\) where channels first \\(CHW\\)"),
        (torch.zeros(2, 3, 64, 64), "shape \\(2, 3, 64, 64\\); expected \\[..., 3, 72, 178\\]"),
        (torch.zeros(72, 178), "expected \\[..., 3, 72, 178\\]"),
        (torch.zeros(1, 3, 72, 178, dtype=torch.int32), "dtype torch.int32"),
    ],
)
def test_bad_images(vae, pixels, match):
    with pytest.raises(ValueError, match=match):
        vae.encode(pixels)


def test_latent_size_mismatch(vae):
    with pytest.raises(ValueError, match="latent has size 16.*expects 32"):
        vae.decoder(torch.zeros(2, 16))


@pytest.mark.parametrize(
    "kwargs",
    [{"latent_dim": 0}, {"latent_dim": 2.0}, {"encoder_channels": (8, 8)}, {"decoder_channels": (8, 8)}],
)
def test_bad_hyperparameters(kwargs):
    with pytest.raises(ValueError):
        ConvVAE(**kwargs)
