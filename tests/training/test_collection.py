"""Collection with several envs: batched envs, worker-side encoding, and TorchRL's Ray collector on a real
local Ray cluster."""

import pytest
import torch
from smoke import smoke
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_vaenav import keys
from torchrl_vaenav.config import validate
from torchrl_vaenav.models import ConvVAE, model_spec
from torchrl_vaenav.training import Trainer, buffer_keys, make_env
from torchrl_vaenav.training.buffer import WORKER, refresh_states, stored


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"collector.num_workers": 0}, "collector.num_workers must be a finite integer > 0"),
        ({"collector.num_workers": 3}, r"frames_per_batch \(100\) must be a multiple of collector.num_workers"),
        ({"collector.backend": "slurm"}, r"collector.backend: unknown 'slurm'; accepted: \['local', 'ray'\]"),
        ({"collector.encode": "gpu"}, r"collector.encode: unknown 'gpu'; accepted: \['main', 'worker'\]"),
    ],
)
def test_bad_collection_configs(tmp_path, changes, match):
    with pytest.raises(ValueError, match=match):
        validate(smoke(tmp_path, **changes))


def replay(actions):
    actions = iter(actions)
    return lambda td: td.set(keys.ACTION, next(actions))


@pytest.mark.parametrize("model", ["continuous", "stm"])
def test_refresh_states_keeps_each_env_apart(tmp_path, model):
    """Two envs' transitions stored in interleaved chunks, as a 2-worker collector writes them: the refresh
    stacks each env's frames with its own history only."""
    torch.manual_seed(0)
    cfg = smoke(tmp_path, model)
    vae = ConvVAE()
    flights = []
    for seed in (0, 1):
        env = make_env(cfg, vae, seed=seed)
        flights.append(env.rollout(30, break_when_any_done=False))
        env.close()
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
    for chunk in range(3):  # env 0's 10 steps, env 1's 10 steps, env 0's next 10 ...
        for worker, data in enumerate(flights):
            part = data[chunk * 10 : (chunk + 1) * 10].clone()
            part[WORKER] = torch.full((10,), worker)
            buffer.extend(part.select(*buffer_keys(model_spec(model))))
    with torch.no_grad():
        for p in vae.encoder.parameters():
            p.mul_(1.5)
    kept = stored(buffer)
    for worker, data in enumerate(flights):
        env = make_env(cfg, vae, seed=worker)
        fresh = env.rollout(30, policy=replay(data[keys.ACTION]), break_when_any_done=False)
        env.close()
        assert torch.equal(fresh[keys.PIXELS], data[keys.PIXELS])
        rows = torch.nonzero(kept[WORKER][:60] == worker).flatten()
        assert not torch.allclose(kept[keys.STATE][rows], fresh[keys.STATE], atol=1e-4)
        flights[worker] = fresh
    refresh_states(buffer, vae.encoder, model_spec(model))
    for worker, fresh in enumerate(flights):
        rows = torch.nonzero(kept[WORKER][:60] == worker).flatten()
        assert torch.allclose(kept[keys.STATE][rows], fresh[keys.STATE], atol=1e-4)
        follows = ~fresh["next", "done"].reshape(-1)[:-1]
        assert torch.allclose(
            kept["next", keys.STATE][rows[:-1]][follows], fresh["next", keys.STATE][:-1][follows], atol=1e-4
        )


def check_workers_encode_with_trained_weights(tmp_path, **changes):
    """After ``update_weights`` the workers' envs encode with the weights the trainer just changed."""
    cfg = smoke(tmp_path, "stm", **{"collector.num_workers": 2, **changes})
    trainer = Trainer(cfg)
    collection = trainer.make_collection(total_frames=300, init_random_frames=0)
    encoder = trainer.vae.encoder
    try:
        batches = iter(collection)
        first = next(batches)
        assert first.shape == (2, 50)
        assert torch.equal(collection.worker_ids(first)[:, 0], torch.tensor([0, 1]))
        with torch.no_grad():
            for p in encoder.parameters():
                p.mul_(1.2)  # what an optimiser step does: an in-place change
        collection.update_weights()
        second = next(batches)
        pixels, latents = second["next", keys.PIXELS], second["next", keys.LATENT]
        with torch.no_grad():
            expected = encoder(pixels)[0]
            for p in encoder.parameters():
                p.div_(1.2)
            stale = encoder(pixels)[0]
        assert not torch.allclose(stale, expected, atol=1e-3), "the change is visible in the latents"
        assert torch.allclose(latents, expected, atol=1e-4)
    finally:
        collection.shutdown()
        trainer.close()


@pytest.mark.parametrize("encode", ["main", "worker"])
def test_local_workers_encode_with_trained_weights(tmp_path, encode):
    check_workers_encode_with_trained_weights(tmp_path, **{"collector.encode": encode})


def check_training_with_two_workers(tmp_path, **changes):
    """A smoke run trains with 2 workers, re-encoding the buffer, and stores half its frames from each."""
    cfg = smoke(tmp_path, "stm", **{"collector.num_workers": 2, "vae.refresh_every": 100, **changes})
    trainer = Trainer(cfg)
    result = trainer.run()
    trainer.close()
    assert result.counters.frames == 300 and result.counters.td3_updates > 0 and result.counters.vae_updates > 0
    workers = stored(trainer.buffer)[WORKER][: len(trainer.buffer)]
    assert torch.bincount(workers.reshape(-1)).tolist() == [150, 150]


@pytest.mark.parametrize("encode", ["main", "worker"])
def test_training_with_two_local_workers(tmp_path, encode):
    check_training_with_two_workers(tmp_path, **{"collector.encode": encode})


def check_a_seeded_collection_repeats(tmp_path, **changes):
    """Two collections of one seeded config, 2 envs each, collect the same frames: a batch of random actions,
    then one of the exploration policy (its Gaussian noise), the same actions and pixels both times; and the
    two workers draw different random actions."""
    runs = []
    for run in range(2):
        trainer = Trainer(smoke(tmp_path / str(run), "stm", **{"collector.num_workers": 2, **changes}))
        collection = trainer.make_collection(total_frames=200, init_random_frames=100)
        try:
            runs.append([(b[keys.ACTION].clone(), b["next", keys.PIXELS].clone()) for b in collection])
        finally:
            collection.shutdown()
            trainer.close()
    first, second = runs
    assert len(first) == len(second) == 2
    for (actions, pixels), (again, pixels_again) in zip(first, second, strict=True):
        assert actions.shape == (2, 50, 2)
        assert torch.equal(actions, again) and torch.equal(pixels, pixels_again)
    assert not torch.equal(first[0][0][0], first[0][0][1]), "each worker draws its own random actions"


@pytest.mark.parametrize("encode", ["main", "worker"])
def test_a_seeded_collection_with_two_local_workers_repeats(tmp_path, encode):
    check_a_seeded_collection_repeats(tmp_path, **{"collector.encode": encode})


@pytest.fixture(scope="module")
def ray_cluster():
    import gc
    from datetime import timedelta

    import ray  # in the dev extra: these tests run a real local cluster, they are not skipped
    from torchrl.weight_update import _ray as ray_weights

    # ray.init forks its servers from this process: first free the cyclic garbage of the tests before (Trainers
    # and their replay buffers), since a fork is refused when the address space it would copy exceeds the
    # machine's memory
    gc.collect()
    # the driver waits this long for each Ray collector to join the weight-sync group (TorchRL: 60 s): the actors
    # start slower beside the other test workers of scripts/test.sh, so give them the test's own patience
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(ray_weights, "_DIST_TIMEOUT", timedelta(seconds=600))
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        yield ray
        ray.shutdown()


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # one Ray cluster at a time: the Ray tests share one test worker
@pytest.mark.timeout(900)
def test_ray_workers_encode_with_trained_weights(tmp_path, ray_cluster):
    check_workers_encode_with_trained_weights(tmp_path, **{"collector.backend": "ray"})
    assert ray_cluster.is_initialized(), "a cluster the caller started is left running"


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # one Ray cluster at a time: the Ray tests share one test worker
@pytest.mark.timeout(900)
def test_training_with_ray_collectors(tmp_path, ray_cluster):
    check_training_with_two_workers(tmp_path, **{"collector.backend": "ray"})


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # one Ray cluster at a time: the Ray tests share one test worker
@pytest.mark.timeout(900)
def test_a_seeded_collection_with_ray_collectors_repeats(tmp_path, ray_cluster):
    check_a_seeded_collection_repeats(tmp_path, **{"collector.backend": "ray"})
