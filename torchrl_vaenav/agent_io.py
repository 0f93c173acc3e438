"""Loading a trained agent from a training checkpoint, for evaluation and deployment (no trainer needed).

A checkpoint trained on any device loads onto the CPU: the weights are mapped there and the loaded
configuration says ``device="cpu"`` (the checkpoint itself still records where it trained).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from omegaconf import OmegaConf

from torchrl_vaenav.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from torchrl_vaenav.config import TrainConfig, validate
from torchrl_vaenav.envs.factory import make_env
from torchrl_vaenav.models import ConvVAE, make_agent, model_spec

CHECKPOINT_KIND = "td3-agent"  # what save_checkpoint stamps on a training checkpoint


@dataclass
class LoadedAgent:
    """The deterministic actor, its VAE (``None`` for mobilenet) and the run's configuration."""

    actor: torch.nn.Module
    vae: ConvVAE | None
    config: TrainConfig
    frames: int

    def make_env(self, *, seed: int = 0, layout=None, layout_seed: int | None = None):
        """An env with this agent's state construction, encoding with this agent's VAE."""
        return make_env(self.config, self.vae, seed=seed, layout=layout, layout_seed=layout_seed)


def load_agent(path: str | Path) -> LoadedAgent:
    """Rebuild the actor (and VAE) saved in a training checkpoint (``latest.pt`` or ``best.pt``).

    Raises:
        CheckpointError: missing, corrupt or foreign files, or weights that do not fit the saved model.
    """
    data = load_checkpoint(path, kind=CHECKPOINT_KIND)
    try:
        saved = dict(data["config"])
        saved["device"] = "cpu"  # the agent is rebuilt on the CPU, wherever it trained (cuda included)
        # the VAE's weights travel in the checkpoint: the file vae.init named where it trained need not exist here
        cfg = validate(
            OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig), saved)), check_files=False
        )
    except Exception as err:
        raise CheckpointError(f"{path}: its configuration is not valid: {err}") from None
    spec = model_spec(cfg.model.name)
    vae = None
    try:
        if spec.uses_vae:
            vae = ConvVAE(**data["vae_hparams"])
            vae.load_state_dict(data["vae"])
        env = make_env(cfg, vae, seed=0)
        actor, _ = make_agent(cfg.model.name, env.action_spec, frames=cfg.model.frames)
        with torch.no_grad():
            actor(env.reset())
        env.close()
        actor.load_state_dict(data["actor"])
    except (KeyError, RuntimeError, ValueError) as err:
        raise CheckpointError(f"{path} does not match a {cfg.model.name!r} agent: {err}") from None
    actor.eval()
    return LoadedAgent(actor, vae, cfg, int(data["counters"]["frames"]))


AGENT_KEYS = ("model", "config", "actor", "vae", "vae_hparams", "counters")  # what load_agent reads


def save_agent(src: str | Path, dst: str | Path) -> Path:
    """Write the flying part of a training checkpoint (actor, VAE, configuration, counters) to ``dst``:
    what :func:`load_agent` needs, without critics, target networks, optimisers or the flight history.

    The result loads with :func:`load_agent` like the full checkpoint (and is about a quarter of its size)
    but cannot resume training.

    Raises:
        CheckpointError: ``src`` is not a valid training checkpoint.
    """
    data = load_checkpoint(src, kind=CHECKPOINT_KIND)
    load_agent(src)  # refuse what would not fly
    payload = {k: data[k] for k in AGENT_KEYS if k in data}
    return save_checkpoint(dst, payload, kind=CHECKPOINT_KIND)


def same_policy(a: str | Path, b: str | Path) -> bool:
    """Whether two training checkpoints hold the same pilot: the same model, actor weights and VAE weights, so
    that their test flights (deterministic, seeded) are the same flights. ``best.pt`` is often ``latest.pt``: the
    periodic evaluation peaked at the end.

    Raises:
        CheckpointError: as :func:`load_agent`, for either file.
    """
    first, second = (load_checkpoint(p, kind=CHECKPOINT_KIND) for p in (a, b))
    if first.get("model") != second.get("model"):
        return False
    for part in ("actor", "vae"):
        x, y = first.get(part) or {}, second.get(part) or {}
        if x.keys() != y.keys() or not all(torch.equal(x[k], y[k]) for k in x):
            return False
    return True
