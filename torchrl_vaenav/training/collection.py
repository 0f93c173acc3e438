"""Collection with several envs: TorchRL batched envs on one machine, TorchRL's Ray collector on many.

Three ways to collect, picked by ``collector.backend`` and ``collector.encode`` (``collector.num_workers``
envs in each case; every batch comes back as ``[num_workers, frames_per_batch / num_workers]``):

``local`` + ``encode=main``
    ``TransformedEnv(ParallelEnv(N, CorridorEnv), state construction)``: the workers step pybullet and
    render; the VAE encode and the frame stacks run once per step for all N envs in the main process,
    with the encoder being trained. Nothing to keep in step.
``local`` + ``encode=worker``
    :class:`torchrl.collectors.MultiSyncCollector` with N worker processes, each an
    :class:`EncoderCollector` over one fully transformed env: each worker encodes its own frames. The
    policy the workers receive is a :class:`PolicyWithEncoder` (the exploration policy plus a copy of
    the VAE encoder), so TorchRL's policy weight sync (``SharedMemWeightSyncScheme``) carries the
    encoder too, and each worker points its env's ``VAEEncode`` at the encoder it received.
``ray``
    :class:`torchrl.collectors.distributed.RayCollector` (``sync=True``) with N remote
    :class:`EncoderCollector` s, the same policy-with-encoder, synced by ``RayWeightSyncScheme``.

In the last two, :meth:`WorkerCollection.update_weights` (called after every round of updates) copies
the trained encoder into the carried copy and has TorchRL send the policy's weights.
"""

from __future__ import annotations

import copy
import functools
import os
from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import EnvBase, EnvCreator, ParallelEnv, TransformedEnv
from torchrl.envs.utils import ExplorationType
from torchrl.weight_update import SharedMemWeightSyncScheme

from torchrl_vaenav.config import BACKENDS, ENCODES
from torchrl_vaenav.models.vae import Encoder
from torchrl_vaenav.transforms import VAEEncode


def find_vae_encode(env: EnvBase) -> VAEEncode | None:
    """The ``VAEEncode`` among the transforms of ``env`` (searching nested ``TransformedEnv`` s)."""
    while isinstance(env, TransformedEnv):
        for t in env.transform:
            if isinstance(t, VAEEncode):
                return t
        env = env.base_env
    return None


class PolicyWithEncoder(TensorDictModuleBase):
    """The exploration policy, carrying a copy of the VAE encoder so that weight sync sends both.

    ``forward`` runs the policy only; the encoder is used by the env's ``VAEEncode`` on the worker
    (:class:`EncoderCollector` wires it up). The copy is stored in the contiguous memory format, the one
    TorchRL's distributed weight transports send and receive; :meth:`pull` refreshes it from the
    encoder being trained.
    """

    def __init__(self, policy: TensorDictModuleBase, encoder: Encoder) -> None:
        super().__init__()
        self.policy = policy
        self.encoder = copy.deepcopy(encoder).to(memory_format=torch.contiguous_format)
        self.encoder.channels_last = False
        self.in_keys = list(policy.in_keys)
        self.out_keys = list(policy.out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.policy(tensordict)

    @torch.no_grad()
    def pull(self, encoder: Encoder) -> None:
        """Copy ``encoder``'s weights into the carried copy (which keeps its own memory format)."""
        for mine, theirs in zip(self.encoder.state_dict().values(), encoder.state_dict().values(), strict=True):
            mine.copy_(theirs)


class EncoderCollector(Collector):
    """A ``Collector`` whose env encodes with the encoder inside its :class:`PolicyWithEncoder` policy.

    Used as ``collector_class`` of the worker processes (``MultiSyncCollector``) and of the Ray collector: the
    received policy weights then update the encoder the env encodes with.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        carriers = [m for m in self.policy.modules() if isinstance(m, PolicyWithEncoder)]
        encode = find_vae_encode(self.env)
        if carriers and encode is not None:
            encode.use_encoder(carriers[0].encoder)

    def set_seed(self, seed: int, static_seed: bool = False) -> int:
        """``Collector.set_seed`` (the env's seed), and this process's torch generator seeded with ``seed``.

        The random actions of the initial frames and the exploration noise come from that generator, and a
        worker process (local or Ray) starts with it seeded from the operating system: unseeded, two runs of
        one seed collect different frames. TorchRL's ``MultiSyncCollector.set_seed`` seeds it in its workers as
        well; a Ray collector's does not."""
        out = super().set_seed(seed, static_seed=static_seed)
        torch.manual_seed(seed)  # this collector is its process's only user of the generator
        return out


class WorkerCollection:
    """A TorchRL collector over ``num_workers`` envs, and how to keep the workers' weights in step.

    Args:
        env: with one local worker, the env to collect from (a plain ``Collector`` over it).
        make_base_env: ``seed -> CorridorEnv`` (no transforms).
        make_env: ``(seed, vae) -> TransformedEnv`` (the full state construction).
        transforms: ``() -> Compose`` of the state construction for ``encode="main"``.
        policy: the exploration policy.
        vae (nn.Module | None): the VAE being trained (``None`` for models that read pixels).
        seeds: one env seed per worker. Worker processes (``encode="worker"``, Ray) are then seeded with TorchRL's
            ``set_seed(seeds[0])``: each worker's env and its process's torch generator (random actions,
            exploration noise), the first with ``seeds[0]`` and each next one with the seed its predecessor's env
            returns, so that a seeded run collects the same frames again.
        backend: ``"local"`` or ``"ray"``; see the module docstring.
        encode: ``"main"`` or ``"worker"``; see the module docstring.
        device: where ``policy`` lives (a GPU only with one env or ``encode="main"``).
        frames_per_batch: frames per collected batch, as TorchRL's ``Collector``.
        total_frames: frames to collect in all, as TorchRL's ``Collector``.
        init_random_frames: frames collected with random actions first, as TorchRL's ``Collector``.
        ray_init: keyword arguments of ``ray.init``. The Ray backend joins the cluster this process is
            already connected to, or the one ``RAY_ADDRESS`` names; otherwise it starts a local cluster
            with one CPU per worker, and stops it again in :meth:`shutdown`.
    """

    def __init__(
        self,
        policy: TensorDictModuleBase,
        *,
        env: EnvBase | None = None,
        make_base_env: Callable[[int], EnvBase] | None = None,
        make_env: Callable[[int, nn.Module | None], EnvBase] | None = None,
        transforms: Callable[[], object] | None = None,
        vae,
        seeds: list[int],
        backend: str = "local",
        encode: str = "main",
        frames_per_batch: int,
        total_frames: int,
        init_random_frames: int = 0,
        ray_init: dict | None = None,
        device: torch.device | str = "cpu",
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"collector.backend: unknown {backend!r}; accepted: {list(BACKENDS)}")
        if encode not in ENCODES:
            raise ValueError(f"collector.encode: unknown {encode!r}; accepted: {list(ENCODES)}")
        n = len(seeds)
        if n < 1 or frames_per_batch % n:
            raise ValueError(
                f"collector.frames_per_batch ({frames_per_batch}) must be a multiple of collector.num_workers ({n})"
            )
        self.backend, self.encode, self.num_workers = backend, encode, n
        self.vae, self.policy = vae, policy
        common = dict(
            frames_per_batch=frames_per_batch,
            total_frames=total_frames,
            init_random_frames=init_random_frames,
            exploration_type=ExplorationType.RANDOM,
        )
        self._started_ray = False
        device = torch.device(device)
        # a policy on a GPU in the main process: the collector moves each step's data there and back
        on_device = {} if device.type == "cpu" else dict(policy_device=device, env_device="cpu", storing_device="cpu")
        if device.type != "cpu" and (backend == "ray" or (encode == "worker" and n > 1)):
            raise ValueError(f"collector workers that run the policy themselves are CPU-only, got device={device}")
        if backend == "local" and n == 1 and env is not None:
            self.collector = Collector(env, policy, auto_register_policy_transforms=False, **common, **on_device)
            self._carrier = None
        elif backend == "local":
            if encode == "main" or vae is None:
                env = TransformedEnv(
                    ParallelEnv(n, [EnvCreator(functools.partial(make_base_env, s)) for s in seeds]), transforms()
                )
                self.collector = Collector(env, policy, auto_register_policy_transforms=False, **common, **on_device)
                self._carrier = None
            else:
                self._carrier = PolicyWithEncoder(policy, vae.encoder)
                self.collector = MultiSyncCollector(
                    [functools.partial(make_env, s, type(vae)(**vae.hparams)) for s in seeds],
                    self._carrier,
                    collector_class=EncoderCollector,
                    cat_results="stack",
                    auto_register_policy_transforms=False,
                    # workers see new weights at update_weights(), never half of an optimiser step
                    weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)},
                    **common,
                )
                self.collector.set_seed(seeds[0])
                self.update_weights()
        else:
            self.collector, self._carrier = self._ray(make_env, policy, vae, seeds, common, ray_init or {})
            self.collector.set_seed(seeds[0])
            self.update_weights()  # before the first batch, random or not

    def _ray(self, make_env, policy, vae, seeds, common, ray_init):
        try:
            import ray  # an optional dependency: the `cluster` extra
            from torchrl.collectors.distributed import RayCollector
        except ImportError as err:
            raise ImportError("collector.backend=ray needs Ray: pip install 'torchrl_vaenav[cluster]'") from err
        # each remote env gets its own VAE; its encoder is replaced by the one the policy carries
        carrier = PolicyWithEncoder(policy, vae.encoder) if vae is not None else policy
        # a local cluster sized for the workers, unless RAY_ADDRESS (or ray_init) names one to join
        local = {} if os.environ.get("RAY_ADDRESS") else {"num_cpus": self.num_workers, "include_dashboard": False}
        init = {**local, "log_to_driver": False, **ray_init}
        self._started_ray = not ray.is_initialized()  # a cluster started here is stopped by shutdown()
        collector = RayCollector(
            [functools.partial(make_env, s, None if vae is None else type(vae)(**vae.hparams)) for s in seeds],
            carrier,
            collector_class=EncoderCollector,
            collector_kwargs={"auto_register_policy_transforms": False},
            num_collectors=self.num_workers,
            sync=True,
            ray_init_config=init,
            remote_configs={"num_cpus": 1},
            **common,
        )
        return collector, carrier

    def worker_ids(self, data: TensorDictBase) -> torch.Tensor:
        """Which worker collected each transition of a batch (``[N, T]`` or, for one env, ``[T]``)."""
        if data.ndim == 1:
            return torch.zeros(data.shape, dtype=torch.int64)
        return torch.arange(data.shape[0]).unsqueeze(1).expand(data.shape).clone()

    def __iter__(self):
        return iter(self.collector)

    def set_layout_mix(self, train_share: float, shuffled_share: float) -> None:
        """Set the mix of the collecting envs' later resets (:meth:`CorridorEnv.set_layout_mix
        <torchrl_vaenav.envs.CorridorEnv.set_layout_mix>`): the main process's env, or each ``ParallelEnv`` worker's.
        The envs of worker collectors (``encode=worker``, Ray) are out of reach: ``RuntimeError``."""
        if not isinstance(self.collector, Collector):
            raise RuntimeError(
                f"the envs of collector.backend={self.backend} collector.encode={self.encode} run in worker "
                "collectors out of this process's reach; set_layout_mix needs backend=local, encode=main"
            )
        self.collector.env.set_layout_mix(train_share, shuffled_share)

    def update_weights(self) -> None:
        """Send the current policy (and, for Ray, encoder) weights to the workers."""
        if isinstance(self._carrier, PolicyWithEncoder):
            self._carrier.pull(self.vae.encoder)
        self.collector.update_policy_weights_()  # local: the policy runs in this process, nothing to send

    def shutdown(self) -> None:
        if self.backend == "ray":
            import ray

            self.collector.shutdown(shutdown_ray=False)
            if self._started_ray:
                ray.shutdown()
        else:
            self.collector.shutdown()
