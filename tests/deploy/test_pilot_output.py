"""A pilot never hands on a command that is not finite or not in [-1, 1]: the tick is refused, not clipped."""

import numpy as np
import pytest
import torch

from torchrl_vaenav.deploy import Pilot, PilotOutputError, PilotSpec, PolicyGraph, export_program
from torchrl_vaenav.deploy.pilot import _torch_runner
from torchrl_vaenav.models import ConvVAE
from torchrl_vaenav.models.agents import Actor
from torchrl_vaenav.models.factory import make_front

FRAME, IMU = np.zeros((72, 178, 3), np.uint8), np.zeros(10, np.float32)
STM = PilotSpec(model="stm", frames=4, state_size=42, height=72, width=178, max_speed=1.0, control_hz=5.0)


def nan_graph() -> PolicyGraph:
    """A ``single`` graph whose actor's first layer holds a NaN: every action is NaN."""
    torch.manual_seed(0)
    spec = PilotSpec(model="single", frames=1, state_size=32, height=72, width=178, max_speed=1.0, control_hz=5.0)
    graph = PolicyGraph(spec, Actor(make_front("single", frames=1)), ConvVAE().encoder).eval()
    with torch.no_grad():
        next(graph.actor.parameters()).view(-1)[0] = float("nan")
    return graph


def test_a_nan_action_is_refused_by_every_backend(tmp_path):
    graph = nan_graph()
    pilots = [
        Pilot(graph.spec, _torch_runner(graph), "torch"),
        Pilot.from_program(export_program(graph, tmp_path / "p.pt2")),
    ]
    for pilot in pilots:
        with pytest.raises(PilotOutputError, match=r"graph returned the action \[nan, nan\]; a command is 2 finite"):
            pilot(FRAME, IMU)  # m/s: the same check, before max_speed scales anything


@pytest.mark.parametrize(
    ("action", "match"),
    [
        ([1.5, 0.0], r"returned the action \[1\.5, 0\.0\]"),
        ([np.inf, 0.0], r"returned the action \[inf, 0\.0\]"),
        ([0.1, 0.2, 0.3], r"returned the action \[0\.1.*, 0\.2.*, 0\.3.*\]"),
    ],
)
def test_an_out_of_range_action_is_refused_and_the_history_kept(action, match):
    history = np.ones((3, 42), np.float32)
    pilot = Pilot(STM, lambda frame, imu, h, first: (np.array(action, np.float32), history), "fake")
    before = pilot._history.copy()
    with pytest.raises(PilotOutputError, match=match + r"; a command is 2 finite values in \[-1, 1\]"):
        pilot.act(FRAME, IMU)
    np.testing.assert_array_equal(pilot._history, before)
    assert pilot._first  # the refused tick did not start the flight


def test_a_non_finite_history_is_refused():
    bad = np.full((3, 42), np.nan, np.float32)
    pilot = Pilot(STM, lambda frame, imu, h, first: (np.zeros(2, np.float32), bad), "fake")
    with pytest.raises(PilotOutputError, match=r"returned a history of shape \[3, 42\] with non-finite values"):
        pilot.act(FRAME, IMU)


def test_the_graph_gets_copies_of_the_callers_arrays():
    frame = np.full((72, 178, 3), 7, np.uint8)

    def scribble(f, imu, history, first):
        f[...] = 0
        history[...] = np.nan
        return np.zeros(2, np.float32), np.zeros((3, 42), np.float32)

    pilot = Pilot(STM, scribble, "fake")
    kept = pilot._history
    pilot.act(frame, IMU)
    assert frame.min() == 7 and np.isfinite(kept).all()
