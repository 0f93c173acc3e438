"""RunLogger: scalars and videos beside each other in the CSV logger's folder and the offline wandb run."""

import json
import math

import numpy as np
import pytest
from durable import durable, inode, record_fsyncs

from torchrl_vaenav.config import TrainConfig
from torchrl_vaenav.evaluation.video import write_gif
from torchrl_vaenav.run_logs import SCALARS, RunLogger, counters_record, read_scalars


def config(backend: str) -> TrainConfig:
    cfg = TrainConfig()
    cfg.logger.backend = backend
    cfg.logger.mode = "offline"
    return cfg


@pytest.fixture
def gif(tmp_path):
    return write_gif([np.full((8, 12, 3), 50 * k, np.uint8) for k in range(3)], tmp_path / "flight.gif", fps=5)


def test_videos_go_where_the_csv_logger_keeps_them(tmp_path, gif):
    (tmp_path / "run").mkdir()
    logger = RunLogger(tmp_path / "run", config("csv"))
    try:
        logger.log("eval/average_distance", 3.0, step=4000)
        copy = logger.log_video("eval/flight", gif, step=4000)
    finally:
        logger.close()
    assert copy == tmp_path / "run" / "csv" / "videos" / "eval" / "flight_4000.gif"
    assert copy.read_bytes() == gif.read_bytes()
    assert read_scalars(tmp_path / "run") == {"eval/average_distance": [(4000, 3.0)]}


def test_bad_videos_are_refused(tmp_path, gif):
    (tmp_path / "run").mkdir()
    logger = RunLogger(tmp_path / "run", config("csv"))
    try:
        with pytest.raises(ValueError, match=r"log_video takes a \.gif or \.mp4 file, got 'flight.avi'"):
            logger.log_video("eval/flight", tmp_path / "flight.avi", step=0)
        with pytest.raises(FileNotFoundError, match="no video at"):
            logger.log_video("eval/flight", tmp_path / "missing.gif", step=0)
    finally:
        logger.close()


def test_the_offline_wandb_run_holds_the_video(tmp_path, gif):
    (tmp_path / "run").mkdir()
    logger = RunLogger(tmp_path / "run", config("wandb"))
    try:
        logger.log("eval/average_distance", 3.0, step=4000)
        logger.log_video("eval/flight", gif, step=4000)
    finally:
        logger.close()
    (run,) = (tmp_path / "run" / "wandb").glob("offline-run-*")
    media = list(run.glob("files/media/videos/**/*.gif"))
    assert len(media) == 1 and media[0].read_bytes() == gif.read_bytes()


def test_eval_video_logs_a_flight_of_the_final_policy(tmp_path):
    from PIL import Image
    from smoke import smoke

    from torchrl_vaenav.config import validate
    from torchrl_vaenav.training import train

    cfg = smoke(tmp_path, "single", **{"eval.video": True, "collector.total_frames": 200})
    result = train(cfg)
    out = tmp_path / "single"
    gif = out / "eval" / "flight.gif"
    with Image.open(gif) as img:
        assert img.n_frames >= 1 and img.size[1] == 432
    assert (out / "csv" / "videos" / "eval" / f"flight_{result.counters.frames}.gif").read_bytes() == gif.read_bytes()
    for bad, message in (
        ({"eval.video": 1}, "eval.video"),
        ({"eval.video": True, "eval.final_flights": 0}, "needs eval.final_flights > 0"),
    ):
        with pytest.raises(ValueError, match=message):
            validate(smoke(tmp_path, "single", **bad))


def test_config_json_is_written_atomically_and_durably(tmp_path, monkeypatch):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text("{}")  # a resumed run's: replaced by a rename, never rewritten in place
    before = inode(run / "config.json")
    flushed = record_fsyncs(monkeypatch)
    RunLogger(run, config("csv")).close()
    assert json.loads((run / "config.json").read_text()) == config("csv").to_dict()
    assert inode(run / "config.json") != before and durable(run / "config.json", flushed)


def test_the_csv_rows_a_resume_drops_are_dropped_atomically_and_durably(tmp_path, monkeypatch):
    run = tmp_path / "run"
    run.mkdir()
    logger = RunLogger(run, config("csv"))
    for step in (100, 200, 300):
        logger.log("train/flights", step / 100, step=step)
    logger.close()
    path = run / SCALARS / "train" / "flights.csv"
    before = inode(path)
    stale = path.with_name(".flights.0a1b2c.tmp.csv")  # a rewrite that a kill interrupted
    stale.write_text("100,9.0\n")
    flushed = record_fsyncs(monkeypatch)
    RunLogger(run, config("csv"), resume_step=200).close()
    assert read_scalars(run) == {"train/flights": [(100, 1.0), (200, 2.0)]}
    assert inode(path) != before and durable(path, flushed)
    assert not stale.exists(), "the interrupted rewrite's file is removed"
    stale.write_text("100,9.0\n")
    assert list(read_scalars(run)) == ["train/flights"], "and never read as a curve"


def test_best_eval_is_null_in_json_until_an_evaluation_scores():
    from torchrl_vaenav.training.td3 import Counters

    assert counters_record(Counters())["best_eval"] is None
    assert counters_record(Counters(best_eval=0.25))["best_eval"] == 0.25
    assert math.isinf(Counters().best_eval), "the trainer itself keeps -inf: any first score beats it"
