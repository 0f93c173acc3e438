"""``CompiledTD3Loss``: TorchRL's ``TD3Loss`` with each of its two losses run as one compiled tensor function."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torchrl.objectives import TD3Loss

from torchrl_vaenav import keys
from torchrl_vaenav.models.agents import Actor, Critic, IdentityFront, LSTMFront, actor_apply, critic_apply

STEPS = "steps_to_next_obs"  # TorchRL's MultiStep output: the TD(0) target discounts by gamma ** steps
_ACTOR_PREFIX = ("module", "0", "module")  # TensorDictSequential -> TensorDictModule -> Actor (make_agent)
_CRITIC_PREFIX = ("module",)  # ValueOperator -> Critic (make_agent)


class CompiledTD3Loss(TD3Loss):
    """TorchRL's ``TD3Loss`` (twin critics, target policy smoothing, delayed actor) whose ``value_loss`` and
    ``actor_loss`` each run as one plain tensor function, compiled with ``torch.compile`` (inductor).

    ``TD3Loss`` computes these losses through TensorDict work per call (a clone, selects, an expand, the
    parameter swaps of ``to_module`` for each network and each twin); on a CPU, at this project's network
    sizes, that dispatch costs about as much as the arithmetic. Here the same arithmetic reads the parent's own
    parameters (``actor_network_params``, ``qvalue_network_params`` and their targets) as tensors, so the
    optimizers, ``SoftUpdate`` and checkpoints are those of ``TD3Loss`` unchanged, and the noise is drawn as the
    parent draws it (``randn_like(action)`` first). Losses and gradients equal the parent's to float rounding
    (``tests/objectives/test_td3_loss.py``).

    Args:
        actor_network: the actor of :func:`~torchrl_vaenav.models.make_agent` (an ``Actor`` followed by
            TorchRL's ``TanhModule``).
        qvalue_network: its critic (a ``ValueOperator`` over a ``Critic``).

    Keyword Args:
        action_spec, num_qvalue_nets, policy_noise, noise_clip, loss_function: as ``TD3Loss``; the compiled
            losses support ``loss_function="l2"`` and two twin critics, the values this project trains with.
        compile: compile the two losses (``torch.compile``; the first call of each takes from about ten seconds,
            with inductor's cache warm, to a few minutes, and needs a C++ compiler). ``False`` runs the same
            tensor functions eagerly.
        **kwargs: passed to ``TD3Loss``.

    Raises:
        TypeError: the networks are not those of ``make_agent`` with a latent front (``single``,
            ``continuous``, ``stm``); MobileNetV2 is not supported.
        ValueError: another loss function, or another number of critics.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from torchrl_vaenav.models import make_agent
        >>> spec = Bounded(-1.0, 1.0, shape=(2,))
        >>> actor, qvalue = make_agent("single", spec)
        >>> _ = actor(TensorDict({"state": torch.zeros(1, 32)}, [1]))
        >>> loss = CompiledTD3Loss(actor, qvalue, action_spec=spec, compile=False)
        >>> loss.make_value_estimator(gamma=0.99)
    """

    def __init__(
        self,
        actor_network,
        qvalue_network,
        *,
        action_spec,
        num_qvalue_nets: int = 2,
        loss_function: str = "l2",
        compile: bool = True,
        **kwargs,
    ) -> None:
        if loss_function != "l2":
            raise ValueError(f"CompiledTD3Loss supports loss_function='l2', got {loss_function!r}")
        if num_qvalue_nets != 2:
            raise ValueError(f"CompiledTD3Loss supports num_qvalue_nets=2 (twin critics), got {num_qvalue_nets!r}")
        actor_net = _inner(actor_network, _ACTOR_PREFIX, Actor, "actor_network")
        critic_net = _inner(qvalue_network, _CRITIC_PREFIX, Critic, "qvalue_network")
        for net, name in ((actor_net, "actor"), (critic_net, "critic")):
            if not isinstance(net.front, IdentityFront | LSTMFront):
                raise TypeError(
                    f"CompiledTD3Loss supports the identity and LSTM fronts (single, continuous, stm); the {name} "
                    f"has a {type(net.front).__name__}: use torchrl's TD3Loss"
                )
        super().__init__(
            actor_network,
            qvalue_network,
            action_spec=action_spec,
            num_qvalue_nets=num_qvalue_nets,
            loss_function=loss_function,
            **kwargs,
        )
        tanh = actor_network.module[1]
        self._tanh_affine = bool(tanh.non_trivial)
        self._tanh_clamp = bool(tanh.clamp)
        self._actor_names = [name for name, _ in actor_net.named_parameters()]
        self._critic_names = [name for name, _ in critic_net.named_parameters()]
        self._compiled = bool(compile)
        value, actor = _value_loss, _actor_loss
        if compile:
            value, actor = torch.compile(value, dynamic=False), torch.compile(actor, dynamic=False)
        self._value_fn, self._actor_fn = value, actor

    # ---------------------------------------------------------------------------------------- params
    @staticmethod
    def _params(td, prefix: tuple, names: list[str]) -> dict[str, torch.Tensor]:
        # read at every call, not cached: a checkpoint load or a device move may replace the tensors
        return {name: td.get((*prefix, *name.split("."))) for name in names}

    def _action_bounds(self, params) -> tuple[torch.Tensor, torch.Tensor]:
        low = params.get((*_ACTOR_PREFIX[:1], "1", f"{keys.ACTION}_low"))
        high = params.get((*_ACTOR_PREFIX[:1], "1", f"{keys.ACTION}_high"))
        return low, high

    def _inputs(self, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        if self.tensor_keys.priority_weight in tensordict.keys():
            raise ValueError(
                "CompiledTD3Loss does not weight by priority: sample without importance weights, or use TD3Loss"
            )
        state_key = self.actor_network.in_keys[0]
        reward = tensordict.get(("next", self.tensor_keys.reward))
        steps = tensordict.get(STEPS, None)
        gamma = self.value_estimator.gamma
        discount = gamma ** steps.to(reward.dtype) if steps is not None else gamma.expand_as(reward)
        return {
            "state": tensordict.get(state_key),
            "next_state": tensordict.get(("next", state_key)),
            "action": tensordict.get(self.tensor_keys.action),
            "reward": reward.reshape(-1),
            "not_terminated": (~tensordict.get(("next", self.tensor_keys.terminated))).to(reward.dtype).reshape(-1),
            "discount": discount.reshape(-1).to(reward.dtype),
        }

    # ---------------------------------------------------------------------------------------- losses
    def value_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        """The twin critics' loss, ``sum_i mean_b (Q_i(s, a) - y)^2``, with ``y = r + gamma^n (1 - terminated)
        min_i Q'_i(s', clamp(pi'(s') + clip(noise)))``: ``TD3Loss.value_loss``'s value and metadata."""
        x = self._inputs(tensordict)
        noise = (torch.randn_like(x["action"]) * self.policy_noise).clamp(-self.noise_clip, self.noise_clip)
        low, high = self._action_bounds(self.actor_network_params)
        loss, current, target, next_value = self._value_fn(
            self._params(self.qvalue_network_params, _CRITIC_PREFIX, self._critic_names),
            self._params(self.target_qvalue_network_params, _CRITIC_PREFIX, self._critic_names),
            self._params(self.target_actor_network_params, _ACTOR_PREFIX, self._actor_names),
            x,
            noise,
            low,
            high,
            self.min_action,
            self.max_action,
            self._tanh_affine,
            self._tanh_clamp,
        )
        metadata = {
            "td_error": (current.detach() - target).pow(2),
            "next_state_value": next_value,
            "pred_value": current.detach(),
            "target_value": target,
        }
        return loss, metadata

    def actor_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        """``-mean_b Q_1(s, pi(s))`` through the first critic (its parameters detached): ``TD3Loss.actor_loss``'s
        value."""
        low, high = self._action_bounds(self.actor_network_params)
        loss, value = self._actor_fn(
            self._params(self.actor_network_params, _ACTOR_PREFIX, self._actor_names),
            self._params(self.qvalue_network_params, _CRITIC_PREFIX, self._critic_names),
            tensordict.get(self.actor_network.in_keys[0]),  # the state: all the actor loss reads
            low,
            high,
            self._tanh_affine,
            self._tanh_clamp,
        )
        return loss, {"state_action_value_actor": value.detach()}


# -------------------------------------------------------------------------------- tensor functions
def _inner(module, prefix: tuple, cls: type, name: str):
    try:
        inner = module.module[int(prefix[1])].module if len(prefix) == 3 else module.module
    except (AttributeError, IndexError, TypeError):
        inner = None
    if not isinstance(inner, cls):
        raise TypeError(
            f"CompiledTD3Loss needs the {name} that torchrl_vaenav.models.make_agent builds (a {cls.__name__} "
            f"inside), got {type(module).__name__}"
        )
    return inner


def _squash(pre: torch.Tensor, low, high, affine: bool, clamp: bool) -> torch.Tensor:
    """TorchRL's ``TanhModule``: ``tanh``, optionally clamped, mapped onto ``[low, high]`` unless that is
    ``[-1, 1]``."""
    out = pre.tanh()
    if clamp:
        eps = torch.finfo(out.dtype).resolution
        out = out.clamp(-1 + eps, 1 - eps)
    if affine:
        out = low + (high - low) * (out + 1) / 2
    return out


def _twin(params: dict[str, torch.Tensor], i: int) -> dict[str, torch.Tensor]:
    return {name: value[i] for name, value in params.items()}


def _value_loss(critic, target_critic, target_actor, x, noise, low, high, min_action, max_action, affine, clamp):
    with torch.no_grad():
        pre = actor_apply(target_actor, x["next_state"])
        next_action = (_squash(pre, low, high, affine, clamp) + noise).clamp(min_action, max_action)
        next_q = [critic_apply(_twin(target_critic, i), x["next_state"], next_action).squeeze(-1) for i in range(2)]
        next_value = torch.minimum(next_q[0], next_q[1])
        target = x["reward"] + x["discount"] * x["not_terminated"] * next_value
    current = torch.stack([critic_apply(_twin(critic, i), x["state"], x["action"]).squeeze(-1) for i in range(2)])
    loss = F.mse_loss(current, target.expand_as(current), reduction="none").sum(0).mean()
    return loss, current, target, next_value


def _actor_loss(actor, critic, state, low, high, affine, clamp):
    action = _squash(actor_apply(actor, state), low, high, affine, clamp)
    first = {name: value[0].detach() for name, value in critic.items()}
    value = critic_apply(first, state, action).squeeze(-1)
    return -value.mean(), value
