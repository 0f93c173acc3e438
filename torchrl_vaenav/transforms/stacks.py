"""``make_transforms``: the state construction of each model, from TorchRL's own transforms."""

from __future__ import annotations

from torchrl.envs.transforms import CatFrames, CatTensors, Compose, ExcludeTransform, UnsqueezeTransform

from torchrl_vaenav import keys
from torchrl_vaenav.models import model_spec
from torchrl_vaenav.models.vae import ConvVAE
from torchrl_vaenav.transforms.mirror import MirrorLateral, mirrored
from torchrl_vaenav.transforms.vae_encode import VAEEncode


def make_transforms(model: str, vae: ConvVAE | None, *, frames: int = 4, mirror: bool = False) -> Compose:
    """The transforms that build ``state`` for ``model`` (paper sections 3.2-3.4, 4.5), from its
    :class:`~torchrl_vaenav.models.ModelSpec` (``features``, ``stacked``).

    ============  ===================================================================  ===============
    model         transforms                                                           ``state``
    ============  ===================================================================  ===============
    single        VAEEncode, CatTensors([latent])                                      ``[32]``
    continuous    VAEEncode, CatTensors([latent]), Unsqueeze(-2), CatFrames(frames)    ``[4, 32]``
    stm           VAEEncode, CatTensors([latent, imu]), Unsqueeze(-2), CatFrames       ``[4, 42]``
    mobilenet     none: the network reads ``pixels`` itself                            (no ``state``)
    ============  ===================================================================  ===============

    ``CatTensors`` keeps its inputs (``del_keys=False``) and their order (``sort=False``: latent first,
    then IMU). ``CatFrames`` pads the start of an episode by repeating its first frame.

    With ``mirror``, the same state is also built from the mirror image of each frame (``MirrorLateral``: the
    frame flipped left-right, the lateral IMU values negated), as ``state_mirror``, for ``optim.mirror``.

    Raises:
        ValueError: an unknown model, a missing VAE, or ``frames < 1``.
    """
    spec = model_spec(model)
    if not spec.features:
        return Compose()
    if vae is None:
        raise ValueError(f"model {model!r} needs a ConvVAE to encode its pixels")
    if isinstance(frames, bool) or not isinstance(frames, int) or frames < 1:
        raise ValueError(f"frames must be a positive integer (the paper stacks 4), got {frames!r}")
    steps = [VAEEncode(vae), CatTensors(list(spec.features), out_key=spec.state_key, del_keys=False, sort=False)]
    states = [spec.state_key]
    if mirror:
        steps += [
            MirrorLateral(in_keys=[keys.PIXELS] + ([keys.IMU] if spec.uses_imu else [])),
            VAEEncode(vae, in_keys=[mirrored(keys.PIXELS)], out_keys=[mirrored(keys.LATENT)]),
            ExcludeTransform(mirrored(keys.PIXELS)),
            CatTensors(
                [mirrored(k) for k in spec.features], out_key=mirrored(spec.state_key), del_keys=False, sort=False
            ),
        ]
        states.append(mirrored(spec.state_key))
    if spec.stacked:
        steps += [
            UnsqueezeTransform(dim=-2, in_keys=states, out_keys=states),
            CatFrames(N=frames, dim=-2, in_keys=states, out_keys=states),
        ]
    return Compose(*steps)
