"""The one edge where plain networks become TensorDict modules: the model registry."""

from __future__ import annotations

from dataclasses import dataclass

from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import TensorSpec
from torchrl.modules import AdditiveGaussianModule, OrnsteinUhlenbeckProcessModule, TanhModule, ValueOperator

from torchrl_vaenav import keys
from torchrl_vaenav.models.agents import Actor, Critic, IdentityFront, LSTMFront, MobileNetFront

PARAM = "param"  # the actor's pre-tanh output
LATENT_DIM = 32  # the VAE's latent (paper: 32)
IMU_DIM = 10  # velocity xyz, acceleration xyz, quaternion w x y z


@dataclass(frozen=True)
class ModelSpec:
    """What distinguishes one model, and the one definition of its state.

    The state is ``features`` (entries of one frame, concatenated in this order along the last
    dimension), stacked over the last ``frames`` frames when ``stacked``. The env's transforms
    (:func:`~torchrl_vaenav.transforms.make_transforms`), the replay buffer's re-encoding
    (:func:`~torchrl_vaenav.training.buffer.refresh_states`), the networks' fronts and the exported pilot
    (:mod:`torchrl_vaenav.deploy.graph`) all read it from here. A model with no ``features`` reads
    ``state_key`` (raw pixels) itself.
    """

    name: str
    state_key: str
    features: tuple[str, ...]
    stacked: bool
    paper: str
    front: str  # which network front reads the state: identity, lstm or mobilenet
    # the default of model.trunk: "separate" (actor and critic each have their own front) or "shared" (one front,
    # trained by the critic's loss and read detached by the actor's: SharedTrunkTD3Loss)
    trunk: str = "separate"

    @property
    def uses_vae(self) -> bool:
        return keys.LATENT in self.features

    @property
    def uses_imu(self) -> bool:
        return keys.IMU in self.features

    @property
    def vmap_critics(self) -> bool:
        """Whether TD3Loss runs the twin critics under ``torch.vmap`` rather than in a loop.

        Only the identity front: ``nn.LSTM`` has no batching rule, and a vmapped MobileNetV2 becomes grouped
        convolutions that cannot use the channels-last format, which made a TD3 update 2x slower than the loop
        (docs/benchmarks.md, "The MobileNetV2 update, made faster").
        """
        return self.front == "identity"

    def feature_size(self, *, latent_dim: int = LATENT_DIM, imu_dim: int = IMU_DIM) -> int:
        """Size of one frame's state vector (0 for a model that reads pixels)."""
        sizes = {keys.LATENT: latent_dim, keys.IMU: imu_dim}
        return sum(sizes[k] for k in self.features)

    def frames_of(self, frames: int) -> int:
        """Frames in the state: ``frames`` for a stacked model, else 1."""
        return frames if self.stacked else 1


MODELS: dict[str, ModelSpec] = {
    "single": ModelSpec("single", keys.STATE, (keys.LATENT,), False, "3.2 single image", "identity"),
    "continuous": ModelSpec("continuous", keys.STATE, (keys.LATENT,), True, "3.3 continuous images", "lstm"),
    "stm": ModelSpec("stm", keys.STATE, (keys.LATENT, keys.IMU), True, "3.4 short-term memory", "lstm"),
    "mobilenet": ModelSpec("mobilenet", keys.PIXELS, (), False, "4.5 MobileNetV2 + TD3", "mobilenet", "shared"),
}
TRUNKS = ("shared", "separate")  # model.trunk's values (None: the model's own, ModelSpec.trunk)


def model_spec(name: str) -> ModelSpec:
    """The :class:`ModelSpec` of ``name``; raises ``ValueError`` naming the accepted models."""
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; accepted: {list(MODELS)}")
    return MODELS[name]


def resolve_trunk(model: str, trunk: str | None = None) -> str:
    """``trunk`` (``model.trunk``), or the model's default where it is ``None``; raises ``ValueError`` for another
    value, and for ``shared`` on a model other than ``mobilenet`` (the latent models' fronts stay separate)."""
    spec = model_spec(model)
    if trunk is None:
        return spec.trunk
    if trunk not in TRUNKS:
        raise ValueError(f"model.trunk must be one of {list(TRUNKS)} or null (the model's default), got {trunk!r}")
    if trunk == "shared" and spec.front != "mobilenet":
        raise ValueError(
            f"model.trunk='shared' shares the MobileNetV2 of model.name='mobilenet'; {model!r} has separate "
            f"{spec.front} fronts: set model.trunk=null or 'separate'"
        )
    return trunk


def make_front(model: str, *, latent_dim: int = LATENT_DIM, imu_dim: int = IMU_DIM, frames: int = 4):
    """A fresh front for ``model``, as its :class:`ModelSpec` says (call twice for separate actor and critic
    copies)."""
    spec = model_spec(model)
    if spec.front == "identity":
        return IdentityFront(spec.feature_size(latent_dim=latent_dim, imu_dim=imu_dim))
    if spec.front == "lstm":
        return LSTMFront(spec.feature_size(latent_dim=latent_dim, imu_dim=imu_dim), frames=frames)
    return MobileNetFront()


def make_agent(name: str, action_spec: TensorSpec, *, frames: int = 4, trunk: str | None = None):
    """Build ``(actor, qvalue)`` TensorDict modules for model ``name``.

    The actor is ``TensorDictSequential(TensorDictModule(Actor, [state], [param]), TanhModule(param ->
    action))`` as in TorchRL's TD3 recipe; the critic a ``ValueOperator`` writing ``state_action_value``.
    ``trunk`` (:func:`resolve_trunk`): ``separate`` gives each its own front; ``shared`` one front object for
    both (train them with :class:`~torchrl_vaenav.objectives.SharedTrunkTD3Loss`). The actor is the same network
    either way, so a saved actor loads into either.
    """
    spec = model_spec(name)
    actor_net = Actor(make_front(name, frames=frames))
    shared = resolve_trunk(name, trunk) == "shared"
    critic_net = Critic(actor_net.front if shared else make_front(name, frames=frames))
    actor = TensorDictSequential(
        TensorDictModule(actor_net, in_keys=[spec.state_key], out_keys=[PARAM]),
        TanhModule(in_keys=[PARAM], out_keys=[keys.ACTION], spec=action_spec),
    )
    qvalue = ValueOperator(critic_net, in_keys=[spec.state_key, keys.ACTION])
    return actor, qvalue


def make_exploration(
    actor,
    action_spec: TensorSpec,
    *,
    kind: str = "gaussian",
    scale: float = 0.2,
    final_scale: float | None = None,
    anneal_frames: int = 1,
):
    """The actor followed by exploration noise, active only under ``ExplorationType.RANDOM``.

    ``gaussian``: independent noise of std ``scale`` per step. ``ou``: Ornstein-Uhlenbeck noise
    (temporally correlated, ``theta = 0.15``, ``sigma = scale``), reset at every episode start
    (needs the env's ``InitTracker``).

    With ``final_scale``, the noise decays linearly from ``scale`` to ``final_scale`` over ``anneal_frames``
    calls of ``step(frames)`` on the noise module (the sequence's last module), TorchRL's own annealing.
    """
    if not scale >= 0:
        raise ValueError(f"exploration scale must be non-negative, got {scale!r}")
    end = 1.0
    if final_scale is not None:
        if not 0 <= final_scale <= scale:
            raise ValueError(f"final exploration scale must lie in [0, scale={scale}], got {final_scale!r}")
        end = final_scale / scale if scale > 0 else 1.0
    anneal = {"annealing_num_steps": max(int(anneal_frames), 1)}
    if kind == "gaussian":
        noise = AdditiveGaussianModule(action_spec, sigma_init=1.0, sigma_end=end, std=float(scale), **anneal)
    elif kind == "ou":
        noise = OrnsteinUhlenbeckProcessModule(
            action_spec, eps_init=1.0, eps_end=end, sigma=float(scale), theta=0.15, dt=1.0, **anneal
        )
    else:
        raise ValueError(f"unknown exploration {kind!r}; accepted: ['gaussian', 'ou']")
    return TensorDictSequential(actor, noise)
