import pickle

import pytest
import torch

from torchrl_vaenav.checkpoint import CheckpointError, load_checkpoint, load_vae, save_checkpoint, save_vae
from torchrl_vaenav.models import ConvVAE


class Evil:
    def __reduce__(self):
        return (print, ("unpickled!",))


def test_vae_round_trip(tmp_path):
    torch.manual_seed(0)
    vae = ConvVAE(decoder_channels=(32, 16, 8))
    path = save_vae(tmp_path / "vae.pt", vae)
    loaded = load_vae(path)
    assert loaded.hparams == vae.hparams
    x = torch.rand(2, 3, 72, 178)
    assert torch.equal(loaded.encode(x), vae.encode(x))
    assert not list(tmp_path.glob("*.tmp")), "no temporary file is left behind"


def test_missing_corrupt_truncated_foreign_and_wrong_kind(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_vae(tmp_path / "nope.pt")
    good = save_vae(tmp_path / "vae.pt", ConvVAE())
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="corrupt"):
        load_vae(truncated)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_vae(garbage)
    evil = tmp_path / "evil.pt"
    evil.write_bytes(pickle.dumps({"format": "torchrl_vaenav-checkpoint", "kind": "vae", "x": Evil()}))
    with pytest.raises(CheckpointError, match="corrupt or not a torchrl_vaenav checkpoint"):
        load_vae(evil)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(CheckpointError, match="not a torchrl_vaenav checkpoint"):
        load_vae(foreign)
    other = save_checkpoint(tmp_path / "agent.pt", {"state_dict": {}}, kind="agent")
    with pytest.raises(CheckpointError, match="holds a 'agent', expected a 'vae'"):
        load_vae(other)


def test_mismatched_weights(tmp_path):
    path = save_checkpoint(
        tmp_path / "vae.pt", {"hparams": ConvVAE().hparams, "state_dict": {"w": torch.zeros(1)}}, kind="vae"
    )
    with pytest.raises(CheckpointError, match="does not match a ConvVAE"):
        load_vae(path)
    assert load_checkpoint(path, kind="vae")["state_dict"]["w"].shape == (1,)
