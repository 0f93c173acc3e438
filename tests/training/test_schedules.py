"""training/schedules.py and training/bookkeeping.py: the loop's schedules and its typed history, by hand."""

import math

import pytest
import torch

from torchrl_vaenav.training.bookkeeping import Counters, History, counters_from, load_fields
from torchrl_vaenav.training.schedules import Annealing, Every, PerFrame


def test_every_is_due_once_per_multiple_passed_and_resumes_at_the_next():
    every = Every(100, frames_done=0)
    assert [every.due(f) for f in (50, 100, 150, 350, 399, 400)] == [False, True, False, True, False, True]
    resumed = Every(100, frames_done=250)  # a run resumed at 250 frames: next due at 300
    assert (resumed.due(299), resumed.due(300)) == (False, True)
    assert not Every(None, frames_done=0).due(10**9), "None: never"


def test_per_frame_carries_the_fraction_over():
    rate = PerFrame(0.3)
    assert [rate.earned(5) for _ in range(4)] == [1, 2, 1, 2]  # 1.5 -> 1 (+0.5), 2.0 -> 2, 1.5 -> 1, 2.0 -> 2


def test_annealing_sets_the_learning_rates_for_the_frames_done():
    params = [torch.nn.Parameter(torch.zeros(1))]
    optimizers = {"actor": torch.optim.Adam(params, lr=1.0), "critic": torch.optim.Adam(params, lr=2.0)}
    annealing = Annealing(
        torch.nn.Sequential(), optimizers, base_lr={"actor": 1.0, "critic": 2.0}, total_frames=100, noise=False,
        lr_final_scale=0.5,
    )  # fmt: skip
    annealing.step(50, frames_done=50)
    assert annealing.actor_lr() == pytest.approx(0.75)
    assert optimizers["critic"].param_groups[0]["lr"] == pytest.approx(1.5)
    annealing.step(500, frames_done=500)  # past total_frames: the final scale
    assert annealing.actor_lr() == pytest.approx(0.5)
    fixed = Annealing(torch.nn.Sequential(), optimizers, {"actor": 1.0}, 100, noise=False, lr_final_scale=None)
    assert fixed.actor_lr() is None


def test_history_round_trips_through_its_checkpoint_record():
    history = History([0.2, 1.0], [3.5, 4.0], [0, 1], [{"frames": 100, "success_rate": 0.5}])
    record = history.record()
    assert record["eval"] == ['{"frames": 100, "success_rate": 0.5}'], "evaluations stored as JSON text"
    assert History.from_record(record) == history
    assert history.recent("flight_distance") == pytest.approx(3.75)


def test_counters_load_in_place_without_the_fields_a_checkpoint_does_not_know():
    counters = Counters(frames=5, td3_updates=9)
    held = counters  # what the update lanes hold
    load_fields(counters, counters_from({"frames": 200, "flights": 3, "removed_long_ago": 1}))
    assert held.frames == 200 and held.flights == 3 and held.td3_updates == 0 and held.best_eval == -math.inf
