"""``VAELoss``: depth reconstruction plus beta-weighted KL, read from replay-buffer samples."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from torchrl_vaenav import keys
from torchrl_vaenav.models.vae import ConvVAE


def gaussian_kl(mean: torch.Tensor, log_variance: torch.Tensor) -> torch.Tensor:
    """``KL(N(mean, exp(log_variance)) || N(0, 1))`` summed over the last dimension."""
    return 0.5 * (mean.pow(2) + log_variance.exp() - 1.0 - log_variance).sum(-1)


class VAELoss(LossModule):
    """The VAE objective on ``pixels -> depth`` pairs of a TensorDict (for example a replay-buffer sample).

    ``loss = loss_reconstruction + beta * loss_kl``, both averaged over the batch:

    - ``loss_reconstruction``: squared error between predicted and true normalised depth, *summed* over
      the pixels: the negative Gaussian log-likelihood of the depth map up to a constant. The sum (not a
      mean) keeps the reconstruction and the KL in the proportion of the evidence lower bound, so
      ``beta = 1`` is the plain VAE; squared error penalises the large errors at obstacle edges (a near
      surface against the far background) more than L1 would.
    - ``loss_kl``: KL divergence of the posterior from the standard normal prior, summed over the latent.

    It also returns ``depth_error_m``, the mean absolute depth error in metres (no gradient).

    Args:
        vae: the :class:`~torchrl_vaenav.models.ConvVAE` to train.
        beta: weight of the KL term (> 0).
        far: the camera's far plane (m), to express the depth error in metres.
        depth_range: if given (m, in ``(0, far]``), the VAE reconstructs the depth clipped at this range: what
            lies farther reads as ``depth_range``, so the latent needs to hold only what is near. ``None`` (the
            default) reconstructs the whole depth map. The depth error is measured against the clipped depth.
        pixels_key (NestedKey): where the RGB frames are read from.
        depth_key (NestedKey): where the true depth maps are read from.
        generator (torch.Generator, optional): draws the posterior samples (default: torch's default
            generator). A loss that runs beside other work on another thread keeps its draws its own.

    Examples:
        >>> vae = ConvVAE()
        >>> loss = VAELoss(vae, beta=1.0)
        >>> batch = TensorDict({"pixels": torch.randint(0, 256, (4, 3, 72, 178), dtype=torch.uint8),
        ...                     "depth": torch.rand(4, 1, 72, 178)}, batch_size=[4])
        >>> out = loss(batch)
        >>> sorted(out.keys())
        ['depth_error_m', 'loss', 'loss_kl', 'loss_reconstruction']
    """

    def __init__(
        self,
        vae: ConvVAE,
        *,
        beta: float = 1.0,
        far: float = 10.0,
        depth_range: float | None = None,
        pixels_key=keys.PIXELS,
        depth_key=keys.DEPTH,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        if not isinstance(beta, int | float) or not math.isfinite(beta) or beta <= 0:
            raise ValueError(f"beta must be a positive finite number, got {beta!r}")
        if not isinstance(far, int | float) or not math.isfinite(far) or far <= 0:
            raise ValueError(f"far must be a positive finite number (m), got {far!r}")
        if depth_range is not None and (
            isinstance(depth_range, bool)
            or not isinstance(depth_range, int | float)
            or not math.isfinite(depth_range)
            or not 0 < depth_range <= far
        ):
            raise ValueError(f"depth_range must be None or a range in (0, far={far}] m, got {depth_range!r}")
        self.vae = vae
        self.beta = float(beta)
        self.far = float(far)
        self.depth_range = None if depth_range is None else float(depth_range)
        self.pixels_key = pixels_key
        self.depth_key = depth_key
        self.generator = generator

    @property
    def in_keys(self):
        return [self.pixels_key, self.depth_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.compute(tensordict)

    def compute(self, tensordict: TensorDictBase) -> TensorDictBase:
        """What :meth:`forward` returns, without the switches TorchRL's ``LossModule`` wraps every ``forward`` in.

        Those switches (``set_exploration_type`` and ``set_recurrent_mode``) set a mode for the whole process on
        entry and put back the one they found on exit; two threads that compute TorchRL losses at once (the
        trainer's VAE lane beside its TD3 updates) interleave their entries and exits and can leave the process
        in the wrong mode after both are done. The VAE reads neither mode, so a thread computing this loss beside
        another loss calls ``compute``.
        """
        pixels = tensordict.get(self.pixels_key)
        depth = tensordict.get(self.depth_key)
        if depth.shape[-3:] != (1, *pixels.shape[-2:]):
            raise ValueError(
                f"depth has shape {tuple(depth.shape)} but pixels {tuple(pixels.shape)}; expected depth "
                f"[..., 1, H, W] beside pixels [..., 3, H, W]"
            )
        pred, mean, log_variance = self.vae(pixels, sample=True, generator=self.generator)
        depth = depth.to(pred.dtype)
        if self.depth_range is not None:
            depth = depth.clamp(max=self.depth_range / self.far)
        reconstruction = (pred - depth).pow(2).sum((-3, -2, -1)).mean()
        kl = gaussian_kl(mean, log_variance).mean()
        with torch.no_grad():
            depth_error = (pred - depth).abs().mean() * self.far
        return TensorDict(
            {
                "loss_reconstruction": reconstruction,
                "loss_kl": kl,
                "loss": reconstruction + self.beta * kl,
                "depth_error_m": depth_error,
            },
            batch_size=[],
        )
