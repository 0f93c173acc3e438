"""``SharedTrunkTD3Loss``: TD3 with one pixel encoder shared by the actor and the twin critics (SAC-AE, DrQ)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictParams, TensorDictSequential
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import ValueOperator
from torchrl.objectives import TD3Loss

from torchrl_vaenav import keys
from torchrl_vaenav.models.agents import Actor, Critic
from torchrl_vaenav.models.factory import PARAM
from torchrl_vaenav.objectives.td3 import _ACTOR_PREFIX, _CRITIC_PREFIX, _inner


class SharedTrunkTD3Loss(TD3Loss):
    """TorchRL's ``TD3Loss`` over an agent whose actor and critic share one front (the trunk: MobileNetV2 on
    pixels), trained by the critic's loss only, with a target copy soft-updated beside the target networks.

    The paper grafts MobileNetV2 onto the first layer of the actor and of the critic and updates it "as Actor and
    Critic Net are updated" (section 4.5). Read as SAC-AE (Yarats et al., 2019) and DrQ(-v2) (Kostrikov et al.;
    Yarats et al., 2021) do: the critic's loss trains the trunk; the actor's loss reads the trunk's features
    detached, so that it trains the actor's fully connected layers only; the target critics read the features of a
    target trunk. Per update the trunk runs three passes (the online forward and backward on ``s``, the target
    forward on ``s'``) instead of about eleven with a network per actor, critic and target
    (``model.trunk=separate``, TorchRL's ``TD3Loss`` over :func:`~torchrl_vaenav.models.make_agent`'s separate
    fronts).

    - ``value_loss(td)``: ``features = trunk(td["pixels"])`` (with gradient), ``next features =
      target_trunk(td["next", "pixels"])`` (without), then ``TD3Loss.value_loss`` over the heads (the actor's and
      critic's fully connected layers, ``Actor.head()``, ``Critic.head()``). It writes the features, detached, into
      ``td["features"]``.
    - ``actor_loss(td)``: ``TD3Loss.actor_loss`` over ``td["features"]``: those the last ``value_loss`` on ``td``
      wrote (computed before the critic's step, as DrQ-v2 reuses its critic's encoding), else a trunk pass without
      gradient.
    - targets: the trunk's parameters are ``encoder_network_params`` (the trunk module's own ``Parameter``\\s, so the
      policy, which holds the same module, flies what the critic trains); their copy
      ``target_encoder_network_params`` is updated by the same ``SoftUpdate(loss, tau=...)`` as the target actor
      and critics (one ``tau``: the target critic, trunk and head, moves as one network, as in
      ``model.trunk=separate``). BatchNorm runs on batch statistics in both, as in ``TD3Loss``'s target networks.

    Optimizers: the critic's over ``qvalue_network_params`` and ``encoder_network_params``
    (:meth:`critic_parameters`), the actor's over ``actor_network_params`` (the head only). ``state_dict`` holds
    the trunk, its target, the heads and their targets.

    Args:
        actor_network: the actor of ``make_agent(..., trunk="shared")``, pixels -> action: an ``Actor`` whose
            front is the trunk, followed by TorchRL's ``TanhModule``. The policy the collector, the evaluation and
            the export use.
        qvalue_network: its critic (a ``ValueOperator`` over a ``Critic`` whose front is the same trunk object).

    Keyword Args:
        action_spec: the action's spec, as ``TD3Loss``'s.
        **kwargs: the other keywords of ``TD3Loss`` (``num_qvalue_nets``, ``policy_noise``, ``noise_clip``,
            ``loss_function``, ...).

    Raises:
        TypeError: the networks are not those of ``make_agent`` with one front shared by actor and critic.

    Examples:
        >>> import torch
        >>> from torchrl.data import Bounded
        >>> from torchrl.objectives import SoftUpdate
        >>> from torchrl_vaenav.models import make_agent
        >>> spec = Bounded(-1.0, 1.0, shape=(2,))
        >>> actor, qvalue = make_agent("mobilenet", spec, trunk="shared")
        >>> loss = SharedTrunkTD3Loss(actor, qvalue, action_spec=spec, loss_function="l2")
        >>> loss.make_value_estimator(gamma=0.99)
        >>> target = SoftUpdate(loss, tau=0.005)
        >>> len(list(loss.critic_parameters())) > len(list(loss.qvalue_network_params.values(True, True)))
        True
    """

    encoder_network: nn.Module
    encoder_network_params: TensorDictParams
    target_encoder_network_params: TensorDictParams

    def __init__(
        self,
        actor_network: TensorDictModule,
        qvalue_network: ValueOperator,
        *,
        action_spec: TensorSpec,
        **kwargs: object,
    ) -> None:
        actor_net = _inner(actor_network, _ACTOR_PREFIX, Actor, "actor_network")
        critic_net = _inner(qvalue_network, _CRITIC_PREFIX, Critic, "qvalue_network")
        if critic_net.front is not actor_net.front:
            raise TypeError(
                "SharedTrunkTD3Loss needs an actor and a critic sharing one front object "
                "(make_agent(..., trunk='shared')); these have separate fronts: use TD3Loss"
            )
        trunk = actor_net.front
        actor_head = TensorDictSequential(
            TensorDictModule(actor_net.head(), in_keys=[keys.FEATURES], out_keys=[PARAM]),
            actor_network.module[1],  # the policy's own TanhModule (its bounds)
        )
        qvalue_head = ValueOperator(critic_net.head(), in_keys=[keys.FEATURES, keys.ACTION])
        self._pixels_key = actor_network.in_keys[0]
        super().__init__(actor_head, qvalue_head, action_spec=action_spec, **kwargs)
        self.convert_to_functional(trunk, "encoder_network", create_target_params=True)

    def critic_parameters(self):
        """What the critic's optimizer steps: the twin critic heads and the trunk."""
        yield from self.qvalue_network_params.values(True, True)
        yield from self.encoder_network_params.values(True, True)

    def _set_in_keys(self):
        super()._set_in_keys()
        inner = {keys.FEATURES, ("next", keys.FEATURES)}
        self._in_keys = [k for k in self._in_keys if k not in inner] + [self._pixels_key, ("next", self._pixels_key)]

    def _encode(self, pixels: torch.Tensor, params: TensorDictParams) -> torch.Tensor:
        with params.to_module(self.encoder_network):
            return self.encoder_network(pixels)

    def _features(self, tensordict: TensorDictBase) -> TensorDictBase:
        """A shallow copy of ``tensordict`` with the features of ``s`` (with gradient) and ``s'`` (target trunk,
        without) in place of the pixels."""
        pixels, next_key = self._pixels_key, ("next", self._pixels_key)
        features = self._encode(tensordict.get(pixels), self.encoder_network_params)
        with torch.no_grad():
            next_features = self._encode(tensordict.get(next_key), self.target_encoder_network_params)
        out = tensordict.exclude(pixels, next_key)
        out.set(keys.FEATURES, features)
        out.set(("next", keys.FEATURES), next_features)
        return out

    def value_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        """``TD3Loss.value_loss`` on the trunk's features; writes them, detached, into ``tensordict["features"]``."""
        td = self._features(tensordict)
        loss, metadata = super().value_loss(td)
        tensordict.set(keys.FEATURES, td.get(keys.FEATURES).detach())
        return loss, metadata

    def actor_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        """``TD3Loss.actor_loss`` on detached features: the trunk gets no gradient from it."""
        if keys.FEATURES not in tensordict.keys():
            with torch.no_grad():
                features = self._encode(tensordict.get(self._pixels_key), self.encoder_network_params)
            tensordict = tensordict.exclude(self._pixels_key, "next")
            tensordict.set(keys.FEATURES, features)
        return super().actor_loss(tensordict.exclude(self._pixels_key, "next"))
