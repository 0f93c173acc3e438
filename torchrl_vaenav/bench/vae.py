"""VAE speed: encode time per frame at batch 1 and 256, one ``VAELoss`` update at batch 32 and 64.

Measures the default network, one with a wider decoder, and the straightforward paper-width network
(encoder 32-64-128-256, decoder 128-64-32), in the channels-last and the default memory format, in one
run.
"""

from __future__ import annotations

import statistics
import time

import torch
from tensordict import TensorDict

from torchrl_vaenav.models import ConvVAE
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


def run(*, repeats: int = 7) -> dict:
    return {
        "torch_threads": torch.get_num_threads(),
        "bars": "encode <= 1 ms/frame batched; update at batch 64 <= 250 ms",
        **{name: measure(repeats, **kwargs) for name, kwargs in VARIANTS.items()},
    }
