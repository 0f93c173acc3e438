"""VAE speed: encode time per frame at batch 1 and 256, one ``VAELoss`` update at batch 32 and 64.

Measures the default network, one with a wider decoder, and the straightforward paper-width network
(encoder 32-64-128-256, decoder 128-64-32), in the channels-last and the default memory format, in one
run; and each of the default decoder's transposed convolutions, forward and backward at batch 32, computed
each way :class:`~torchrl_vaenav.models.deconv.ConvTranspose2d` can (``decoder_layers``: what
``DECODER_METHODS`` is chosen from).
"""

from __future__ import annotations

import statistics
import time

import torch
from tensordict import TensorDict

from torchrl_vaenav.models import ConvVAE
from torchrl_vaenav.models.deconv import METHODS, ConvTranspose2d
from torchrl_vaenav.objectives import VAELoss

VARIANTS = {
    "default (16-32-64-128 / 64-16-8), channels_last": {},
    "default, contiguous": {"channels_last": False},
    "wider decoder (16-32-64-128 / 64-32-16), channels_last": {"decoder_channels": (64, 32, 16)},
    "paper widths (32-64-128-256 / 128-64-32), channels_last": {
        "encoder_channels": (32, 64, 128, 256),
        "decoder_channels": (128, 64, 32),
    },
    "paper widths, contiguous": {
        "encoder_channels": (32, 64, 128, 256),
        "decoder_channels": (128, 64, 32),
        "channels_last": False,
    },
}


def _median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def measure(repeats: int = 7, **vae_kwargs) -> dict:
    torch.manual_seed(0)
    vae = ConvVAE(**vae_kwargs)
    loss = VAELoss(vae)
    opt = torch.optim.Adam(vae.parameters(), lr=1e-3)
    out = {"parameters": sum(p.numel() for p in vae.parameters())}
    for batch in (1, 256):
        pixels = torch.randint(0, 256, (batch, 3, 72, 178), dtype=torch.uint8)
        out[f"encode_ms_per_frame_batch_{batch}"] = round(
            _median_ms(lambda p=pixels: vae.encode(p), repeats) / batch, 3
        )
    for batch in (32, 64):
        data = TensorDict(
            {
                "pixels": torch.randint(0, 256, (batch, 3, 72, 178), dtype=torch.uint8),
                "depth": torch.rand(batch, 1, 72, 178),
            },
            batch_size=[batch],
        )

        def update(data=data):
            value = loss(data)["loss"]
            opt.zero_grad()
            value.backward()
            opt.step()

        out[f"update_ms_batch_{batch}"] = round(_median_ms(update, repeats), 1)
    return out


def decoder_layers(repeats: int = 7, *, batch: int = 32) -> dict:
    """Forward and backward (input, weight and bias gradients) of each transposed convolution of the default
    decoder at ``batch`` (ms), by each method, with the weight channels-last and contiguous; the input
    channels-last, as the decoder passes it."""
    torch.manual_seed(0)
    vae = ConvVAE()
    x = vae.decoder.fc(torch.randn(batch, vae.latent_dim)).reshape(batch, -1, 1, 3)
    out = {}
    for layer in vae.decoder.deconvs:
        if isinstance(layer, ConvTranspose2d):
            x = x.detach().contiguous(memory_format=torch.channels_last).requires_grad_(True)
            chosen, probe = layer.method, torch.randn(layer(x).shape)
            times = {}
            for fmt, name in ((torch.channels_last, "channels_last"), (torch.contiguous_format, "contiguous")):
                layer.to(memory_format=fmt)
                for method in METHODS:
                    layer.method = method
                    backward = lambda layer=layer, x=x, probe=probe: (layer(x) * probe).sum().backward()  # noqa: E731
                    times[f"{method}, {name} weight"] = round(_median_ms(backward, repeats), 1)
            layer.method = chosen
            key = f"{layer.in_channels}->{layer.out_channels}, kernel {layer.kernel_size}, input {tuple(x.shape[-2:])}"
            out[key] = {"ms_forward_backward": times, "decoder_uses": chosen}
        x = layer(x)
    return out


def run(*, repeats: int = 7, layers_only: bool = False) -> dict:
    layers = {"decoder_layers": decoder_layers(repeats)}
    if layers_only:
        return {"torch_threads": torch.get_num_threads(), **layers}
    return {
        "torch_threads": torch.get_num_threads(),
        "bars": "encode <= 1 ms/frame batched; update at batch 64 <= 250 ms",
        **{name: measure(repeats, **kwargs) for name, kwargs in VARIANTS.items()},
        **layers,
    }
