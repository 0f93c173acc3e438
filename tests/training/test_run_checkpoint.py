"""training/run_checkpoint.py: the checkpoint's state version and its one migration, the run folder's clean-up."""

import dataclasses
import os
from pathlib import Path

import pytest
import torch
from smoke import smoke

from torchrl_vaenav.agent_io import CHECKPOINT_KIND
from torchrl_vaenav.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from torchrl_vaenav.training import Trainer
from torchrl_vaenav.training.buffer import DUMP_PREFIX
from torchrl_vaenav.training.lanes import lane_generator
from torchrl_vaenav.training.run_checkpoint import STATE_VERSION, migrate, prepare_output_dir


def _version_0(payload: dict) -> dict:
    """``payload`` as a checkpoint written before the state version: without what later versions added."""
    old = {k: v for k, v in payload.items() if k not in ("state_version", "timing")}
    old["history"] = {k: v for k, v in payload["history"].items() if k != "flight_passed"}
    old["rng"] = {k: v for k, v in payload["rng"].items() if k not in ("mirror", "vae")}
    return old


def test_migrate_fills_in_what_a_version_0_checkpoint_lacks():
    payload = {
        "vae": {},
        "history": {"flight_reward": [1.0], "flight_distance": [2.0], "eval": []},
        "rng": {"torch": torch.get_rng_state()},
        "counters": {"frames": 100},
    }
    new = migrate(payload, seed=7)
    assert new["state_version"] == STATE_VERSION and "state_version" not in payload, "the old payload is left"
    assert new["history"]["flight_passed"] == [] and new["history"]["flight_reward"] == [1.0]
    assert new["timing"] == {} and new["counters"] == {"frames": 100}
    for lane in ("mirror", "vae"):  # the seeded state: a run that had not drawn from the lane's generator
        assert torch.equal(new["rng"][lane], lane_generator(7, lane).get_state())
    assert "vae" not in migrate({k: v for k, v in payload.items() if k != "vae"}, seed=7)["rng"]
    assert migrate(new, seed=7) is new, "a checkpoint of this version is read as it is"


@pytest.mark.parametrize("version", [STATE_VERSION + 1, "1", -1])
def test_migrate_refuses_a_version_it_does_not_read(version):
    with pytest.raises(CheckpointError, match=f"state version {version!r}: this torchrl_vaenav reads versions 0 to"):
        migrate({"state_version": version}, seed=0)


def test_a_version_0_checkpoint_resumes(tmp_path):
    cfg = smoke(tmp_path, "stm", **{"eval.final_flights": 0, "replay_buffer.keep_last_dump": True})
    cfg.collector.total_frames = 200
    trainer = Trainer(cfg)
    trainer.run()
    trainer.close()
    latest = Path(cfg.output_dir) / "latest.pt"
    payload = load_checkpoint(latest, kind=CHECKPOINT_KIND)
    assert payload["state_version"] == STATE_VERSION
    for key in ("format", "version", "kind", "sha256"):  # the file's own fields: save_checkpoint writes them
        payload.pop(key, None)
    save_checkpoint(latest, _version_0(payload), kind=CHECKPOINT_KIND)

    resumed = dataclasses.replace(cfg, resume=True)
    resumed.collector = dataclasses.replace(cfg.collector, total_frames=300)
    again = Trainer(resumed)
    try:
        assert again.buffer_restored and again.counters.frames == 200
        assert again.history.flight_reward == payload["history"]["flight_reward"]
        assert again.history.flight_passed == [] and again.timing.td3 == 0.0
        assert torch.equal(again.mirror_rng.get_state(), lane_generator(cfg.seed, "mirror").get_state())
        assert torch.equal(again.vae_rng.get_state(), lane_generator(cfg.seed, "vae").get_state())
        result = again.run()
    finally:
        again.close()
    assert result.counters.frames == 300 and result.counters.td3_updates > payload["counters"]["td3_updates"]
    assert load_checkpoint(latest, kind=CHECKPOINT_KIND)["state_version"] == STATE_VERSION


def test_prepare_output_dir_unlinks_stale_links_and_keeps_what_they_point_to(tmp_path):
    out, elsewhere = tmp_path / "run", tmp_path / "elsewhere"
    out.mkdir()
    elsewhere.mkdir()
    (elsewhere / "keep.txt").write_text("not the run's")
    os.symlink(elsewhere, out / f".{DUMP_PREFIX}300-abc.tmp")  # a linked folder by a dump's temporary name
    os.symlink(elsewhere / "keep.txt", out / f".{DUMP_PREFIX}400-def.tmp")
    os.symlink(elsewhere / "keep.txt", out / ".latest.pt.ghi.tmp")
    (out / f".{DUMP_PREFIX}500-jkl.tmp").mkdir()  # what a kill during a dump leaves
    (out / f".{DUMP_PREFIX}500-jkl.tmp" / "storage").write_bytes(b"x")
    prepare_output_dir(out, resume=False)
    assert list(out.iterdir()) == []
    assert (elsewhere / "keep.txt").read_text() == "not the run's"


def test_evaluate_flies_a_named_fixed_corridor(tmp_path):
    trainer = Trainer(smoke(tmp_path, "single"))
    try:
        first = trainer.evaluate(2, layout="random-3001")
        config = trainer._eval_envs["random-3001"].base_env.config
        assert (config.layout, config.layout_seed) == ("random", 3001)
        assert trainer.evaluate(2, layout="random-3001") == first, "one fixed corridor, flown from the same seeds"
        assert len({record.layout for record in trainer.last_records}) == 1
        trainer.evaluate(1, layout="7-5-8")
        assert trainer.last_records[0].layout == (7, 5, 8)
        trainer.evaluate(1, layout="random")  # drawn anew at every flight, as eval.layouts allows
        assert trainer._eval_envs["random"].base_env.config.layout_seed is None
        with pytest.raises(ValueError, match="unknown test corridor 'maze'"):
            trainer.evaluate(1, layout="maze")
    finally:
        trainer.close()
