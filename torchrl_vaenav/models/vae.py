"""The convolutional VAE of the paper's Figure 3: RGB in, depth map out, a 32-d latent between.

Encoder: four 4 x 4 convolutions with stride 2 and ReLU on ``[3, 72, 178]``,
``72 x 178 -> 35 x 88 -> 16 x 43 -> 7 x 20 -> 2 x 9``, flattened into two linear heads for the mean and
log-variance of the latent.

Decoder: a linear layer to ``1024 x 1 x 3``, then four transposed convolutions with the paper's kernels
(5 x 7), (6 x 8), (7 x 8), (8 x 6). Strides and padding are chosen to land exactly on ``72 x 178``
without cropping: stride 2 everywhere in height (``1 -> 5 -> 14 -> 33 -> 72``), and in width strides
(2, 2, 3, 2) with padding 1 in the third layer (``3 -> 11 -> 28 -> 87 -> 178``). A sigmoid maps the
output to normalised depth in [0, 1].

Input scaling: ``uint8`` images are divided by 255; floating images are taken as already in [0, 1].
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from torchrl_vaenav.models.deconv import ConvTranspose2d

IMAGE_SHAPE = (3, 72, 178)
DEPTH_SHAPE = (1, 72, 178)
DECODER_SEED = 1024  # channels of the 1 x 3 map the decoder's linear layer produces (paper Figure 3)
DECODER_KERNELS = ((5, 7), (6, 8), (7, 8), (8, 6))
DECODER_STRIDES = ((2, 2), (2, 2), (2, 3), (2, 2))
DECODER_PADDING = ((0, 0), (0, 0), (0, 1), (0, 0))
# how each transposed convolution is computed (models/deconv.py): the same layers and results, the fastest way
# for the layer's shape on the CPU (docs/benchmarks.md, "The VAE's transposed convolutions")
DECODER_METHODS = ("fold", "native", "native", "phase")


def check_image(pixels: torch.Tensor, shape: tuple[int, int, int] = IMAGE_SHAPE) -> torch.Tensor:
    """Validate ``[..., 3, H, W]`` RGB and return it as float in [0, 1].

    Raises:
        ValueError: a wrong shape (HWC where CHW is expected is named as such) or dtype.
    """
    if not isinstance(pixels, torch.Tensor):
        raise ValueError(f"pixels must be a torch.Tensor, got {type(pixels).__name__}")
    c, h, w = shape
    expected = f"expected [..., {c}, {h}, {w}] (channels first) as uint8 or float in [0, 1]"
    if pixels.dim() < 3:
        raise ValueError(f"pixels have shape {tuple(pixels.shape)}; {expected}")
    if tuple(pixels.shape[-3:]) != shape:
        if tuple(pixels.shape[-3:]) == (h, w, c):
            raise ValueError(
                f"pixels have shape {tuple(pixels.shape)}: channels last (HWC) where channels first (CHW) "
                f"is expected; use pixels.permute(..., 2, 0, 1). {expected}"
            )
        raise ValueError(f"pixels have shape {tuple(pixels.shape)}; {expected}")
    if pixels.dtype == torch.uint8:
        return pixels.float().div_(255.0)
    if not torch.is_floating_point(pixels):
        raise ValueError(f"pixels have dtype {pixels.dtype}; {expected}")
    return pixels


def _conv_out(n: int, k: int = 4, s: int = 2) -> int:
    return (n - k) // s + 1


class _MemoryFormat:
    channels_last: bool

    @property
    def memory_format(self) -> torch.memory_format:
        return torch.channels_last if self.channels_last else torch.contiguous_format


class Encoder(_MemoryFormat, nn.Module):
    """RGB ``[..., 3, 72, 178]`` -> ``(mean, log_variance)``, each ``[..., latent_dim]``."""

    def __init__(self, latent_dim: int, channels: Sequence[int], image_shape: tuple[int, int, int]) -> None:
        super().__init__()
        layers, c_in = [], image_shape[0]
        h, w = image_shape[1:]
        for c in channels:
            layers += [nn.Conv2d(c_in, c, kernel_size=4, stride=2), nn.ReLU(inplace=True)]
            c_in, h, w = c, _conv_out(h), _conv_out(w)
        if h < 1 or w < 1:
            raise ValueError(f"image {image_shape} is too small for {len(channels)} stride-2 convolutions")
        self.convs = nn.Sequential(*layers)
        self.image_shape = image_shape
        self.latent_dim = latent_dim
        self.channels_last = True  # a bool, not a torch.memory_format: Ray's pickler cannot send those
        self.mean = nn.Linear(c_in * h * w, latent_dim)
        self.log_variance = nn.Linear(c_in * h * w, latent_dim)

    def forward(self, pixels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = check_image(pixels, self.image_shape)
        batch = x.shape[:-3]
        x = x.reshape(-1, *self.image_shape).contiguous(memory_format=self.memory_format)
        h = self.convs(x).flatten(1)
        return self.mean(h).reshape(*batch, -1), self.log_variance(h).reshape(*batch, -1)


class Decoder(_MemoryFormat, nn.Module):
    """Latent ``[..., latent_dim]`` -> normalised depth ``[..., 1, 72, 178]`` in [0, 1]."""

    def __init__(self, latent_dim: int, channels: Sequence[int]) -> None:
        super().__init__()
        if len(channels) != 3:
            raise ValueError(f"decoder_channels needs 3 widths (the 4th layer outputs depth), got {list(channels)}")
        self.latent_dim = latent_dim
        self.channels_last = True
        self.fc = nn.Linear(latent_dim, DECODER_SEED * 1 * 3)
        widths = [DECODER_SEED, *channels, 1]
        layers = []
        shapes = zip(DECODER_KERNELS, DECODER_STRIDES, DECODER_PADDING, DECODER_METHODS, strict=True)
        for i, (k, s, p, method) in enumerate(shapes):
            layers.append(ConvTranspose2d(widths[i], widths[i + 1], k, s, padding=p, method=method))
            layers.append(nn.ReLU(inplace=True) if i < 3 else nn.Sigmoid())
        self.deconvs = nn.Sequential(*layers)

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        if latent.shape[-1] != self.latent_dim:
            raise ValueError(
                f"latent has size {latent.shape[-1]} in its last dimension; the decoder expects {self.latent_dim}"
            )
        batch = latent.shape[:-1]
        x = self.fc(latent.reshape(-1, self.latent_dim)).reshape(-1, DECODER_SEED, 1, 3)
        x = x.contiguous(memory_format=self.memory_format)
        return self.deconvs(x).reshape(*batch, *DEPTH_SHAPE)


class ConvVAE(nn.Module):
    """Convolutional VAE mapping RGB to depth (paper section 3.2, Figure 3).

    Args:
        latent_dim: size of the latent code (the paper's 32).
        encoder_channels: widths of the four convolutions.
        decoder_channels: widths of the first three transposed convolutions (the fourth outputs depth).
        channels_last: run the convolutions in the channels-last memory format (faster on this CPU).

    The default widths were chosen by ``python -m torchrl_vaenav.bench vae`` to meet the update-time
    bar on a 2-core CPU (see ``docs/benchmarks.md``).

    Examples:
        >>> vae = ConvVAE()
        >>> pixels = torch.randint(0, 256, (8, 3, 72, 178), dtype=torch.uint8)
        >>> depth, mean, log_variance = vae(pixels)
        >>> depth.shape, mean.shape
        (torch.Size([8, 1, 72, 178]), torch.Size([8, 32]))
    """

    def __init__(
        self,
        latent_dim: int = 32,
        *,
        encoder_channels: Sequence[int] = (16, 32, 64, 128),
        decoder_channels: Sequence[int] = (64, 16, 8),
        channels_last: bool = True,
    ) -> None:
        super().__init__()
        if isinstance(latent_dim, bool) or not isinstance(latent_dim, int) or latent_dim < 1:
            raise ValueError(f"latent_dim must be a positive integer, got {latent_dim!r}")
        if len(encoder_channels) != 4 or any(c < 1 for c in (*encoder_channels, *decoder_channels)):
            raise ValueError(
                f"encoder_channels needs 4 positive widths and decoder_channels 3, got {list(encoder_channels)} "
                f"and {list(decoder_channels)}"
            )
        self.latent_dim = latent_dim
        self.hparams = {
            "latent_dim": latent_dim,
            "encoder_channels": list(encoder_channels),
            "decoder_channels": list(decoder_channels),
            "channels_last": bool(channels_last),
        }
        self.encoder = Encoder(latent_dim, encoder_channels, IMAGE_SHAPE)
        self.decoder = Decoder(latent_dim, decoder_channels)
        self.encoder.channels_last = self.decoder.channels_last = bool(channels_last)
        self.to(memory_format=torch.channels_last if channels_last else torch.contiguous_format)
        for layer in self.decoder.deconvs:  # "fold" reads its weight as one [C_in, C_out*k_h*k_w] matrix, and the
            if isinstance(layer, ConvTranspose2d) and layer.method == "fold":  # fused Adam steps a contiguous
                layer.to(memory_format=torch.contiguous_format)  # weight about 3x faster than a channels-last one

    def forward(self, pixels: torch.Tensor, *, sample: bool = True, generator: torch.Generator | None = None):
        """``pixels [..., 3, 72, 178]`` -> ``(depth [..., 1, 72, 178], mean, log_variance)``.

        With ``sample`` the decoder reads a reparameterised sample of the posterior (drawn from ``generator``,
        or torch's default generator), else its mean.
        """
        mean, log_variance = self.encoder(pixels)
        if sample:
            noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
            z = mean + noise * (0.5 * log_variance).exp()
        else:
            z = mean
        return self.decoder(z), mean, log_variance

    @torch.no_grad()
    def encode(self, pixels: torch.Tensor) -> torch.Tensor:
        """The posterior mean ``[..., latent_dim]``, without building a graph."""
        return self.encoder(pixels)[0]
