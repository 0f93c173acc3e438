"""Crafted ONNX pilots: ``Pilot.from_onnx`` refuses them before onnxruntime reads anything."""

import json

import numpy as np
import onnx
import pytest
import torch

from torchrl_vaenav.deploy import Pilot, PilotSpec, PolicyGraph, UnsafeArchiveError, export_onnx
from torchrl_vaenav.deploy.pilot import META_KEY
from torchrl_vaenav.models import ConvVAE
from torchrl_vaenav.models.agents import Actor
from torchrl_vaenav.models.factory import make_front

FRAME, IMU = np.zeros((72, 178, 3), np.uint8), np.zeros(10, np.float32)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """An untrained ``single`` pilot exported to ONNX, and its action on a grey frame."""
    torch.manual_seed(0)
    spec = PilotSpec(model="single", frames=1, state_size=32, height=72, width=178, max_speed=1.0, control_hz=5.0)
    graph = PolicyGraph(spec, Actor(make_front("single", frames=1)), ConvVAE().encoder).eval()
    path = export_onnx(graph, tmp_path_factory.mktemp("onnx") / "single.onnx")
    with torch.no_grad():
        expected = graph(torch.from_numpy(FRAME)).numpy()
    return path, expected


def crafted(src, dst, change):
    model = onnx.load(src, load_external_data=False)
    change(model)
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(model.SerializeToString())
    return dst


def test_the_exported_model_loads_and_flies(exported):
    path, expected = exported
    np.testing.assert_allclose(Pilot.from_onnx(path).act(FRAME, IMU), expected, atol=1e-5)


@pytest.mark.parametrize("location", ["../outside.bin", "/etc/hostname", "weights.bin"])
def test_external_data_is_refused_wherever_it_points(exported, tmp_path, location):
    path, _ = exported
    (tmp_path / "outside.bin").write_bytes(b"\0" * 4096)
    (tmp_path / "model").mkdir()
    (tmp_path / "model" / "weights.bin").write_bytes(b"\0" * 4096)

    def external(model):
        tensor = model.graph.initializer[0]
        size = len(tensor.raw_data)
        tensor.ClearField("raw_data")
        tensor.data_location = onnx.TensorProto.EXTERNAL
        for key, value in (("location", location), ("offset", "0"), ("length", str(size))):
            entry = tensor.external_data.add()
            entry.key, entry.value = key, value

    model = crafted(path, tmp_path / "model" / "pilot.onnx", external)
    with pytest.raises(UnsafeArchiveError, match=rf"keeps its data in another file \('{location}'\); exported pilots"):
        Pilot.from_onnx(model)


def test_an_operator_the_export_never_emits_is_refused(exported, tmp_path):
    path, _ = exported

    def swap(model):
        next(n for n in model.graph.node if n.op_type == "Relu").op_type = "Softplus"

    with pytest.raises(UnsafeArchiveError, match=r"runs ai\.onnx::Softplus, which torchrl_vaenav's export never emits"):
        Pilot.from_onnx(crafted(path, tmp_path / "op.onnx", swap))

    def custom(model):
        model.opset_import.add(domain="com.microsoft", version=1)
        node = next(n for n in model.graph.node if n.op_type == "Relu")
        node.domain = "com.microsoft"

    with pytest.raises(
        UnsafeArchiveError, match=r"operator domains \['', 'com\.microsoft'\]; exported pilots use only"
    ):
        Pilot.from_onnx(crafted(path, tmp_path / "domain.onnx", custom))

    def function(model):
        model.functions.add(name="f", domain="")

    with pytest.raises(UnsafeArchiveError, match="holds model-local functions"):
        Pilot.from_onnx(crafted(path, tmp_path / "function.onnx", function))


@pytest.mark.parametrize(
    ("fields", "match"),
    [
        ({"max_speed": float("nan")}, r"max_speed must be a finite number in \(0, 10\] m/s, got nan"),
        ({"frames": 10**9}, r"frames must be an integer in \[1, 1\] for model 'single', got 1000000000"),
        ({"width": 178.0}, r"width must be an integer in \[1, 4096\] for model 'single', got 178\.0"),
    ],
)
def test_a_spec_with_absurd_values_is_refused(exported, tmp_path, fields, match):
    path, _ = exported

    def edit(model):
        entry = next(e for e in model.metadata_props if e.key == META_KEY)
        entry.value = json.dumps({**json.loads(entry.value), **fields})

    with pytest.raises(ValueError, match=rf"spec\.onnx: {META_KEY} metadata: pilot spec: {match}"):
        Pilot.from_onnx(crafted(path, tmp_path / "spec.onnx", edit))


def test_a_model_without_the_pilot_metadata_is_refused(exported, tmp_path):
    path, _ = exported
    with pytest.raises(UnsafeArchiveError, match=rf"has no '{META_KEY}' metadata: not exported by torchrl_vaenav"):
        Pilot.from_onnx(crafted(path, tmp_path / "bare.onnx", lambda m: m.ClearField("metadata_props")))
