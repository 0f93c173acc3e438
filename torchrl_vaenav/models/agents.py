"""Actor and critic networks of the four models (paper sections 3.2-3.4 and 4.5), as plain modules.

Every network is a *front* that turns the model's state into 32 features, followed by fully
connected layers:

- actor: front -> 4 fully connected layers -> 2 pre-tanh values (the tanh is applied by TorchRL's
  ``TanhModule`` in :func:`~torchrl_vaenav.models.factory.make_agent`);
- critic: front(state) concatenated with the action -> 3 fully connected layers -> Q. TD3Loss makes
  the twin copy (``num_qvalue_nets=2``).

Fronts: ``single`` is the identity on the 32-d latent; ``continuous`` and ``stm`` run a one-layer
LSTM (hidden 8) over the 4 stacked frames and flatten its 4 outputs to 32 (``torch.nn.LSTM``; TD3Loss
runs the twin critics of these models in a loop, as ``vmap`` has no batching rule for its kernel);
``mobilenet`` is torchvision's MobileNetV2, untrained, with ``k = 32`` outputs, on raw pixels, in the
channels-last memory format (its twin critics also run in a loop: see ``ModelSpec.vmap_critics``). The latent
models' actor and critic get separate fronts; ``mobilenet``'s share one by default (``ModelSpec.trunk``: one
MobileNetV2 trained by the critic's loss, read detached by the actor's, as in SAC-AE and DrQ; see
:class:`~torchrl_vaenav.objectives.SharedTrunkTD3Loss`). ``head()`` gives the fully connected part of either
network alone, on the front's 32 features, with the same parameters.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
import torch.nn.functional as F
from torch import nn

FEATURES = 32  # what every front hands to the fully connected layers (paper: k = 32)
ACTOR_HIDDEN = (256, 256, 128)  # 4 fully connected layers: in -> 256 -> 256 -> 128 -> 2
CRITIC_HIDDEN = (256, 256)  # 3 fully connected layers: in + 2 -> 256 -> 256 -> 1


def _mlp(sizes: Sequence[int]) -> nn.Sequential:
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class IdentityFront(nn.Module):
    """``state [..., 32]`` -> ``[..., 32]``."""

    def __init__(self, features: int = FEATURES) -> None:
        super().__init__()
        self.features = features

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        if state.shape[-1] != self.features:
            raise ValueError(f"state has {state.shape[-1]} features in its last dimension, expected {self.features}")
        return state


class LSTMFront(nn.Module):
    """``state [..., frames, input_size]`` -> the LSTM's ``frames`` outputs flattened, ``[..., frames * hidden]``."""

    def __init__(self, input_size: int, *, frames: int = 4, hidden: int = 8) -> None:
        super().__init__()
        self.input_size, self.frames, self.hidden = input_size, frames, hidden
        # torch's fused LSTM kernel: about twice as fast as TorchRL's Python LSTM on a CPU, with the same
        # parameters; it does not run under torch.vmap, so TD3Loss loops over the twin critics for these
        # fronts (ModelSpec.vmap_critics)
        self.lstm = nn.LSTM(input_size, hidden, num_layers=1, batch_first=True)

    @property
    def features(self) -> int:
        return self.frames * self.hidden

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        if tuple(state.shape[-2:]) != (self.frames, self.input_size):
            raise ValueError(
                f"state has shape {tuple(state.shape)}, expected [..., {self.frames}, {self.input_size}] "
                "(stacked frames)"
            )
        batch = state.shape[:-2]
        out, _ = self.lstm(state.reshape(-1, self.frames, self.input_size))
        return out.reshape(*batch, self.features)


class MobileNetFront(nn.Module):
    """``pixels [..., 3, H, W]`` uint8 -> MobileNetV2 (untrained) -> ``[..., k]``.

    The network runs in the channels-last memory format (its convolution weights and every activation):
    on this project's CPU, oneDNN's kernels for it make the TD3 update faster than the default contiguous
    format, with the same weights and outputs
    (docs/benchmarks.md, "The MobileNetV2 update, made faster"). ``channels_last=False`` keeps the default format.
    """

    def __init__(self, k: int = FEATURES, *, channels_last: bool = True) -> None:
        super().__init__()
        from torchvision.models import mobilenet_v2

        self.features = k
        self.channels_last = channels_last
        self.net = mobilenet_v2(weights=None, num_classes=k)
        if channels_last:
            self.net.to(memory_format=torch.channels_last)

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        batch = pixels.shape[:-3]
        x = pixels.reshape(-1, *pixels.shape[-3:])
        x = x.float().div(127.5).sub(1.0) if x.dtype == torch.uint8 else x * 2.0 - 1.0
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        return self.net(x).reshape(*batch, self.features)


class Actor(nn.Module):
    """``state`` -> 2 pre-tanh action values. ``mlp``: the fully connected layers to use (default: new ones)."""

    def __init__(self, front: nn.Module, hidden: Sequence[int] = ACTOR_HIDDEN, *, mlp: nn.Module | None = None) -> None:
        super().__init__()
        self.front = front
        self.mlp = _mlp([front.features, *hidden, 2]) if mlp is None else mlp

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return self.mlp(self.front(state))

    def head(self) -> Actor:
        """This actor's fully connected layers (the same parameters) on the front's features ``[..., k]``."""
        return Actor(IdentityFront(self.front.features), mlp=self.mlp)


class Critic(nn.Module):
    """``(state, action)`` -> Q ``[..., 1]``. ``mlp``: the fully connected layers to use (default: new ones)."""

    def __init__(
        self, front: nn.Module, hidden: Sequence[int] = CRITIC_HIDDEN, *, mlp: nn.Module | None = None
    ) -> None:
        super().__init__()
        self.front = front
        self.mlp = _mlp([front.features + 2, *hidden, 1]) if mlp is None else mlp

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.mlp(torch.cat([self.front(state), action], dim=-1))

    def head(self) -> Critic:
        """This critic's fully connected layers (the same parameters) on ``(features [..., k], action)``."""
        return Critic(IdentityFront(self.front.features), mlp=self.mlp)


# ------------------------------------------------------------------------------- as tensor functions
# The forwards above, written over explicit parameters (keyed as ``named_parameters()`` names them), for
# losses that run as one compiled function (``CompiledTD3Loss``): no module state, and an LSTM unrolled over
# its few frames, which inductor fuses (its lowering of ``nn.LSTM``'s fused kernel does not run on the CPU).
# Equal to the modules' forwards to float rounding (tests/objectives/test_td3_loss.py).
def _mlp_apply(params: Mapping[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
    layers = sorted(int(name.split(".")[1]) for name in params if name.startswith("mlp.") and name.endswith(".weight"))
    for j, layer in enumerate(layers):
        x = F.linear(x, params[f"mlp.{layer}.weight"], params[f"mlp.{layer}.bias"])
        if j < len(layers) - 1:
            x = torch.relu(x)
    return x


def _front_apply(params: Mapping[str, torch.Tensor], state: torch.Tensor) -> torch.Tensor:
    """``IdentityFront`` (no parameters) or ``LSTMFront``: ``[..., frames, input]`` -> ``[..., frames * hidden]``."""
    if "front.lstm.weight_ih_l0" not in params:
        return state
    w_ih, w_hh = params["front.lstm.weight_ih_l0"], params["front.lstm.weight_hh_l0"]
    hidden = w_hh.shape[-1]
    batch, frames = state.shape[:-2], state.shape[-2]
    gates_in = F.linear(state, w_ih, params["front.lstm.bias_ih_l0"] + params["front.lstm.bias_hh_l0"])
    h = state.new_zeros(*batch, hidden)
    c = state.new_zeros(*batch, hidden)
    outs = []
    for t in range(frames):  # torch's gate order: input, forget, cell, output
        i, f, g, o = (gates_in[..., t, :] + F.linear(h, w_hh)).chunk(4, dim=-1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        outs.append(h)
    return torch.cat(outs, dim=-1)


def actor_apply(params: Mapping[str, torch.Tensor], state: torch.Tensor) -> torch.Tensor:
    """``Actor.forward`` over ``params`` (an identity or LSTM front): ``state`` -> 2 pre-tanh action values."""
    return _mlp_apply(params, _front_apply(params, state))


def critic_apply(params: Mapping[str, torch.Tensor], state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """``Critic.forward`` over ``params`` (an identity or LSTM front): ``(state, action)`` -> Q ``[..., 1]``."""
    return _mlp_apply(params, torch.cat([_front_apply(params, state), action], dim=-1))
