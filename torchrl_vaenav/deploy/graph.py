"""The trained perception and policy as one plain ``nn.Module``: frame + IMU (+ history) -> action.

``PolicyGraph`` is what is exported (ONNX, ``torch.export``) and what the torch backend of the
:class:`~torchrl_vaenav.deploy.Pilot` runs. It reproduces the env's state construction exactly: the
encoder's posterior mean (``VAEEncode``), latent followed by the IMU for ``stm`` (``CatTensors``), and for
the stacked models the last ``frames`` states, with an episode's first state repeated to fill the stack
(``CatFrames``' padding). It holds no state itself: the history goes in and comes out.

Inputs, by model:

=============  =================================================================  ===================
model          inputs                                                             outputs
=============  =================================================================  ===================
single         ``frame [72, 178, 3] uint8``                                       ``action [2]``
continuous     ``frame``, ``history [frames - 1, 32]``, ``first [] bool``         ``action``, ``history``
stm            ``frame``, ``imu [10] float32``, ``history [frames - 1, 42]``,     ``action``, ``history``
               ``first``
mobilenet      ``frame``                                                          ``action``
=============  =================================================================  ===================

``action`` is the actor's output in [-1, 1] (the env's action); multiply by ``max_speed`` for m/s.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import torch
from torch import nn

from torchrl_vaenav import keys
from torchrl_vaenav.models import IMU_DIM, model_spec
from torchrl_vaenav.models.agents import Actor
from torchrl_vaenav.models.vae import Encoder

IMU_SIZE = IMU_DIM
# What a spec may say (a spec read from a file is checked against these before anything is built from it).
MAX_FRAMES = 64
MAX_STATE_SIZE = 4096
MAX_IMAGE_SIDE = 4096  # pixels
MAX_SPEED = 10.0  # m/s: ten times the simulator's UAV; beyond it a spec is refused as absurd
MAX_CONTROL_HZ = 1000.0


@dataclass(frozen=True)
class PilotSpec:
    """What a runtime needs to know about a graph (stored beside an exported model).

    Args:
        model: a name of :data:`~torchrl_vaenav.models.MODELS`.
        frames: states in the stack (1 for the unstacked models, 2 to ``MAX_FRAMES`` for the stacked ones).
        state_size: size of one state vector (0 for mobilenet, which reads pixels).
        height, width: the frame's size (pixels, 1 to ``MAX_IMAGE_SIDE``).
        max_speed: the speed of an action of +-1 (m/s, above 0 and at most ``MAX_SPEED``).
        control_hz: decisions per second (above 0 and at most ``MAX_CONTROL_HZ``).

    Raises:
        ValueError: a field of the wrong type or outside its range, naming the field and what is accepted
            (a spec read from a file is data: it is checked before anything is built from it).
    """

    model: str
    frames: int
    state_size: int  # 0 for mobilenet (no state vector)
    height: int
    width: int
    max_speed: float
    control_hz: float

    def __post_init__(self) -> None:
        if not isinstance(self.model, str):
            raise ValueError(f"pilot spec: model must be a string, got {type(self.model).__name__}")
        try:
            model = model_spec(self.model)
        except ValueError as err:  # naming the accepted models
            raise ValueError(f"pilot spec: {err}") from None
        frames = (2, MAX_FRAMES) if model.stacked else (1, 1)
        state = (0, 0) if not model.features else (model.feature_size(latent_dim=1), MAX_STATE_SIZE)
        for name, (low, high) in {
            "frames": frames,
            "state_size": state,
            "height": (1, MAX_IMAGE_SIDE),
            "width": (1, MAX_IMAGE_SIDE),
        }.items():
            value = getattr(self, name)
            if type(value) is not int or not low <= value <= high:
                raise ValueError(
                    f"pilot spec: {name} must be an integer in [{low}, {high}] for model {self.model!r}, got {value!r}"
                )
        for name, high, unit in (("max_speed", MAX_SPEED, " m/s"), ("control_hz", MAX_CONTROL_HZ, " Hz")):
            value = getattr(self, name)
            if type(value) not in (int, float) or not math.isfinite(value) or not 0 < value <= high:
                raise ValueError(f"pilot spec: {name} must be a finite number in (0, {high:g}]{unit}, got {value!r}")

    @classmethod
    def from_dict(cls, data, *, source: str = "pilot spec") -> PilotSpec:
        """The spec held by ``data`` (a parsed JSON object), with exactly the fields of :class:`PilotSpec`.

        Raises:
            ValueError: not an object, missing or unknown fields, or a field as :class:`PilotSpec` refuses
                it; the message starts with ``source``.
        """
        names = [f.name for f in fields(cls)]
        if not isinstance(data, dict):
            raise ValueError(f"{source}: the pilot spec is not a JSON object, got {type(data).__name__}")
        missing, unknown = [n for n in names if n not in data], sorted(set(map(str, data)) - set(names))
        if missing or unknown:
            raise ValueError(f"{source}: the pilot spec lacks {missing} / has unknown {unknown}; accepted: {names}")
        try:
            return cls(**data)
        except ValueError as err:
            raise ValueError(f"{source}: {err}") from None

    @property
    def stacked(self) -> bool:
        return model_spec(self.model).stacked

    @property
    def uses_imu(self) -> bool:
        return model_spec(self.model).uses_imu

    @property
    def uses_vae(self) -> bool:
        return model_spec(self.model).uses_vae

    def input_names(self) -> list[str]:
        names = ["frame"]
        if self.uses_imu:
            names.append("imu")
        if self.stacked:
            names += ["history", "first"]
        return names

    def output_names(self) -> list[str]:
        return ["action", "history_out"] if self.stacked else ["action"]

    def to_dict(self) -> dict:
        return asdict(self)


class PolicyGraph(nn.Module):
    """Encoder (if any) + state construction + actor + tanh, for one frame at a time (see the module doc)."""

    def __init__(self, spec: PilotSpec, actor: Actor, encoder: Encoder | None) -> None:
        super().__init__()
        if (encoder is None) == spec.uses_vae:
            raise ValueError(f"model {spec.model!r} {'needs' if encoder is None else 'has no'} VAE encoder")
        self.spec = spec
        self.actor = actor
        self.encoder = encoder

    def _state(self, pixels: torch.Tensor, imu: torch.Tensor | None) -> torch.Tensor:
        # the entries of ModelSpec.features, in its order (CatTensors with sort=False in the env)
        entries = {keys.LATENT: self.encoder(pixels.unsqueeze(0))[0][0], keys.IMU: imu}
        parts = [entries[k] for k in model_spec(self.spec.model).features]
        return torch.cat(parts) if len(parts) > 1 else parts[0]

    def forward(self, frame, *rest):
        """``rest`` is the model's inputs after ``frame`` (``spec.input_names()``), in that order: ``imu`` only
        for ``stm``, so ``continuous`` takes ``(frame, history, first)``."""
        rest = list(rest)
        imu = rest.pop(0) if self.spec.uses_imu else None
        history, first = rest if self.spec.stacked else (None, None)
        pixels = frame.permute(2, 0, 1)  # HWC (as cameras give it) -> CHW (as the env stores it)
        if not self.spec.uses_vae:  # the network reads the pixels itself
            return torch.tanh(self.actor(pixels.unsqueeze(0))[0])
        state = self._state(pixels, imu)
        if not self.spec.stacked:
            return torch.tanh(self.actor(state.unsqueeze(0))[0])
        previous = torch.where(first, state.unsqueeze(0).expand_as(history), history)
        stacked = torch.cat([previous, state.unsqueeze(0)], dim=0)
        action = torch.tanh(self.actor(stacked.unsqueeze(0))[0])
        return action, stacked[1:]

    def example_inputs(self) -> tuple[torch.Tensor, ...]:
        """Inputs of the right shapes and dtypes (a grey frame, zero IMU, empty history, first tick)."""
        s = self.spec
        inputs = [torch.full((s.height, s.width, 3), 128, dtype=torch.uint8)]
        if s.uses_imu:
            inputs.append(torch.zeros(IMU_SIZE))
        if s.stacked:
            inputs += [torch.zeros(s.frames - 1, s.state_size), torch.tensor(True)]
        return tuple(inputs)


def policy_graph(agent) -> PolicyGraph:
    """The :class:`PolicyGraph` of a :class:`~torchrl_vaenav.agent_io.LoadedAgent` (weights shared)."""
    from torchrl_vaenav.sim import SimConfig

    cfg = agent.config
    model = cfg.model.name
    model_def = model_spec(model)
    actor_net = agent.actor[0].module
    box = agent.actor[1].spec
    box = box[keys.ACTION] if keys.ACTION in box.keys() else box
    low, high = box.space.low, box.space.high
    if not (torch.all(low == -1) and torch.all(high == 1)):
        raise ValueError(f"the actor's action box is [{low.tolist()}, {high.tolist()}], expected [-1, 1]")
    encoder = agent.vae.encoder if agent.vae is not None else None
    latent = agent.vae.latent_dim if agent.vae is not None else 0
    state_size = model_def.feature_size(latent_dim=latent, imu_dim=IMU_SIZE)
    sim = SimConfig()
    spec = PilotSpec(
        model=model,
        frames=model_def.frames_of(cfg.model.frames),
        state_size=state_size,
        height=sim.height,
        width=sim.width,
        max_speed=sim.max_speed,
        control_hz=cfg.env.control_hz,
    )
    return PolicyGraph(spec, actor_net, encoder).eval()
