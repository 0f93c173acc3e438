"""The operator lists the loaders accept are exactly what exporting the four models emits."""

import json
import zipfile

import numpy as np
import onnx
import pytest
import torch

from torchrl_vaenav.deploy import ONNX_OPERATORS, Pilot, PilotSpec, PolicyGraph, export_onnx, export_program
from torchrl_vaenav.deploy.archive import OPERATORS
from torchrl_vaenav.deploy.pilot import _torch_runner
from torchrl_vaenav.models import ConvVAE
from torchrl_vaenav.models.agents import Actor
from torchrl_vaenav.models.factory import make_front

MODELS = {"single": (1, 32), "continuous": (4, 32), "stm": (4, 42), "mobilenet": (1, 0)}


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    """``{model: (graph, .pt2 path, .onnx path)}`` for untrained graphs of the four models."""
    tmp, out = tmp_path_factory.mktemp("exports"), {}
    for model, (frames, state_size) in MODELS.items():
        torch.manual_seed(0)
        spec = PilotSpec(
            model=model, frames=frames, state_size=state_size, height=72, width=178, max_speed=1.0, control_hz=5.0
        )
        encoder = ConvVAE().encoder if spec.uses_vae else None
        graph = PolicyGraph(spec, Actor(make_front(model, frames=frames)), encoder).eval()
        out[model] = graph, export_program(graph, tmp / f"{model}.pt2"), export_onnx(graph, tmp / f"{model}.onnx")
    return out


def test_the_lists_are_exactly_the_exported_operators(exports):
    targets, onnx_ops = set(), set()
    for _, program, onnx_path in exports.values():
        with zipfile.ZipFile(program) as z:
            model = json.loads(z.read(next(n for n in z.namelist() if n.endswith("/models/model.json"))))
        targets |= {node["target"] for node in model["graph_module"]["graph"]["nodes"]}
        onnx_ops |= {node.op_type for node in onnx.load(onnx_path).graph.node}
    assert targets == OPERATORS
    assert onnx_ops == ONNX_OPERATORS


def test_every_model_loads_and_agrees_with_its_graph(exports):
    rng = np.random.default_rng(0)
    ticks = [
        (rng.integers(0, 256, (72, 178, 3), dtype=np.uint8), rng.normal(size=10).astype(np.float32)) for _ in range(3)
    ]
    for graph, program, onnx_path in exports.values():
        eager = Pilot(graph.spec, _torch_runner(graph), "torch")
        loaded = [Pilot.from_program(program), Pilot.from_onnx(onnx_path)]
        for frame, imu in ticks:  # one flight: the stacked models carry their history across ticks
            expected = eager.act(frame, imu)
            for pilot in loaded:
                np.testing.assert_allclose(pilot.act(frame, imu), expected, atol=1e-5)
