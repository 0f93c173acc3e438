"""The one edge where plain networks become TensorDict modules: the model registry."""

from __future__ import annotations

from dataclasses import dataclass

from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import TensorSpec
from torchrl.modules import AdditiveGaussianModule, OrnsteinUhlenbeckProcessModule, TanhModule, ValueOperator

from torchrl_vaenav import keys
from torchrl_vaenav.models.agents import Actor, Critic, make_front

PARAM = "param"  # the actor's pre-tanh output


@dataclass(frozen=True)
class ModelSpec:
    """What distinguishes one model: the entry its networks read, and whether it needs the VAE."""

    name: str
    state_key: str
    uses_vae: bool
    paper: str
    deactivate_vmap: bool = False  # run TD3Loss's twin critics in a loop instead of under vmap


MODELS: dict[str, ModelSpec] = {
    "single": ModelSpec("single", keys.STATE, True, "3.2 single image"),
    "continuous": ModelSpec("continuous", keys.STATE, True, "3.3 continuous images", deactivate_vmap=True),
    "stm": ModelSpec("stm", keys.STATE, True, "3.4 short-term memory", deactivate_vmap=True),
    "mobilenet": ModelSpec("mobilenet", keys.PIXELS, False, "4.5 MobileNetV2 + TD3", deactivate_vmap=True),
}


def model_spec(name: str) -> ModelSpec:
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; accepted: {list(MODELS)}")
    return MODELS[name]


def make_agent(name: str, action_spec: TensorSpec, *, frames: int = 4):
    """Build ``(actor, qvalue)`` TensorDict modules for model ``name``.

    The actor is ``TensorDictSequential(TensorDictModule(Actor, [state], [param]), TanhModule(param ->
    action))`` as in TorchRL's TD3 recipe; the critic a ``ValueOperator`` writing ``state_action_value``.
    """
    spec = model_spec(name)
    actor_net = Actor(make_front(name, frames=frames))
    critic_net = Critic(make_front(name, frames=frames))
    actor = TensorDictSequential(
        TensorDictModule(actor_net, in_keys=[spec.state_key], out_keys=[PARAM]),
        TanhModule(in_keys=[PARAM], out_keys=[keys.ACTION], spec=action_spec),
    )
    qvalue = ValueOperator(critic_net, in_keys=[spec.state_key, keys.ACTION])
    return actor, qvalue


def make_exploration(actor, action_spec: TensorSpec, *, kind: str = "gaussian", scale: float = 0.2):
    """The actor followed by exploration noise, active only under ``ExplorationType.RANDOM``.

    ``gaussian``: independent noise of std ``scale`` per step. ``ou``: Ornstein-Uhlenbeck noise
    (temporally correlated, ``theta = 0.15``, ``sigma = scale``), reset at every episode start
    (needs the env's ``InitTracker``).
    """
    if not scale >= 0:
        raise ValueError(f"exploration scale must be non-negative, got {scale!r}")
    if kind == "gaussian":
        noise = AdditiveGaussianModule(action_spec, sigma_init=1.0, sigma_end=1.0, std=float(scale))
    elif kind == "ou":
        noise = OrnsteinUhlenbeckProcessModule(
            action_spec, eps_init=1.0, eps_end=1.0, sigma=float(scale), theta=0.15, dt=1.0
        )
    else:
        raise ValueError(f"unknown exploration {kind!r}; accepted: ['gaussian', 'ou']")
    return TensorDictSequential(actor, noise)
