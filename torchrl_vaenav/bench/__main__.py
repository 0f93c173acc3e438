"""``python -m torchrl_vaenav.bench {env,vae,train,update,collect,pilot} ...``: benchmarks that print JSON."""

from __future__ import annotations

import argparse
import json
import logging
import platform
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m torchrl_vaenav.bench", description=__doc__)
    sub = parser.add_subparsers(dest="what", required=True)
    env = sub.add_parser("env", help="env steps/s against the bare render rate; memory over a long run")
    env.add_argument("--steps", type=int, default=3000, help="steps per throughput measurement")
    env.add_argument("--soak-steps", type=int, default=20000, help="steps of the memory run")
    env.add_argument("--workers", type=int, default=2, help="ParallelEnv workers")
    env.add_argument("--figure", default=None, help="also draw the soak's memory over its steps to this .png")
    vae = sub.add_parser("vae", help="VAE encode and update times")
    vae.add_argument("--repeats", type=int, default=7, help="timed repeats per figure (the median is printed)")
    vae.add_argument(
        "--layers-only", action="store_true", help="only the decoder's transposed convolutions, by each method"
    )
    tr = sub.add_parser("train", help="where the training time goes, for one model")
    tr.add_argument("--model", default="stm", help="single, continuous, stm or mobilenet")
    tr.add_argument("--frames", type=int, default=1000, help="frames collected after the random ones, with updates")
    tr.add_argument("--init", type=int, default=500, help="random initial frames (no updates)")
    tr.add_argument("--utd-ratio", type=float, default=1.0, help="TD3 updates per frame")
    tr.add_argument("--workers", type=int, default=1, help="collector.num_workers")
    tr.add_argument("--batch-size", type=int, default=None, help="TD3 batch (default: replay_buffer.batch_size)")
    tr.add_argument("--encode", default="main", choices=["main", "worker"], help="collector.encode")
    tr.add_argument(
        "--ref",
        metavar="CHECKOUT",
        help="also run this benchmark from another checkout of the project (e.g. a `git worktree` of an older "
        "commit), alternating with this one, each run in a fresh process; prints both and their ratio. --frames, "
        "--init, --utd-ratio and --batch-size apply to both; --workers, --encode, --compile and --frozen-vae to this "
        "checkout only (the reference runs its defaults)",
    )
    tr.add_argument("--repeats", type=int, default=3, help="with --ref: runs of each (the median is compared)")
    tr.add_argument(
        "--trunk",
        choices=["shared", "separate"],
        default=None,
        help="model.trunk (mobilenet: one MobileNetV2 for actor and critics, or one each; default: the model's); "
        "with --ref, for this checkout only",
    )
    tr.add_argument(
        "--compile",
        action="store_true",
        help="optim.compile=true (CompiledTD3Loss), compiled before the timed run (the seconds it took are printed); "
        "with --ref, for this checkout only",
    )
    tr.add_argument(
        "--frozen-vae",
        metavar="VAE_PT",
        help="vae.init=VAE_PT vae.train=false (a VAE fitted before RL, as the whole-corridor recipes train: no VAE "
        "updates); with --ref, for this checkout only",
    )
    up = sub.add_parser("update", help="the TD3 update alone on a synthetic batch, and its parts")
    up.add_argument("--model", default="stm", help="single, continuous, stm or mobilenet")
    up.add_argument("--batch-size", type=int, default=None, help="TD3 batch (default: replay_buffer.batch_size)")
    up.add_argument("--threads", type=int, default=1, help="torch threads")
    up.add_argument("--iters", type=int, default=40, help="calls per timed repeat")
    up.add_argument("--repeats", type=int, default=5, help="timed repeats per figure (the median is printed)")
    up.add_argument("--compile", action="store_true", help="optim.compile=true (CompiledTD3Loss)")
    up.add_argument(
        "--trunk", choices=["shared", "separate"], default=None, help="model.trunk (default: the model's own)"
    )
    up.add_argument(
        "--compare-trunks",
        type=int,
        metavar="PAIRS",
        default=None,
        help="mobilenet only: time the shared-trunk update against the separate one (the update before issue 43), "
        "in this process, alternating, PAIRS timings of each (--batch-size, --threads apply)",
    )
    co = sub.add_parser("collect", help="collection frames/s: 1 env, N batched envs (encode in main/worker), Ray")
    co.add_argument("--model", default="stm", help="single, continuous, stm or mobilenet")
    co.add_argument("--frames", type=int, default=1000, help="frames timed per measurement (after one warm-up batch)")
    co.add_argument("--workers", type=int, default=2, help="envs collecting at once")
    co.add_argument("--repeats", type=int, default=3, help="measurements per setting (the median is printed)")
    co.add_argument("--ray", action="store_true", help="also measure TorchRL's RayCollector (local cluster)")
    pi = sub.add_parser("pilot", help="Pilot decision latency per tick: torch, onnxruntime, torch.export")
    pi.add_argument("--checkpoint", required=True, help="a training checkpoint (latest.pt or best.pt)")
    pi.add_argument("--ticks", type=int, default=1000, help="control ticks timed per backend")
    pi.add_argument("--threads", type=int, default=1, help="intra-op threads of torch and onnxruntime")
    args = parser.parse_args(argv)
    import torchrl  # noqa: F401  (torchrl sets its logger's level on import: import first, then quieten it)

    logging.getLogger("torchrl").setLevel(logging.WARNING)  # keep stdout pure JSON
    if args.what == "env":
        from torchrl_vaenav.bench.env import run

        for name in ("steps", "soak_steps", "workers"):
            if getattr(args, name) < 1:
                parser.error(f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}")
        if args.figure and not args.figure.endswith(".png"):
            parser.error(f"--figure must be a .png path, got {args.figure!r}")
        result = run(steps=args.steps, soak_steps=args.soak_steps, workers=args.workers)
    elif args.what == "vae":
        from torchrl_vaenav.bench.vae import run

        if args.repeats < 1:
            parser.error(f"--repeats must be at least 1, got {args.repeats}")
        result = run(repeats=args.repeats, layers_only=args.layers_only)
    elif args.what == "train":
        from torchrl_vaenav.bench.train import run
        from torchrl_vaenav.config import TrainConfig

        batch = TrainConfig().replay_buffer.batch_size if args.batch_size is None else args.batch_size
        if args.frames < 1 or args.init < batch or args.utd_ratio <= 0 or args.workers < 1 or batch < 1:
            parser.error(
                f"--frames must be >= 1, --init >= the TD3 batch ({batch}), --utd-ratio > 0, --workers >= 1, "
                f"--batch-size >= 1; got {args.frames}, {args.init}, {args.utd_ratio}, {args.workers}, {batch}"
            )
        if args.frozen_vae is not None:
            if not Path(args.frozen_vae).is_file():
                parser.error(f"--frozen-vae {args.frozen_vae}: no such file (a VAE checkpoint of recipes/fit_vae.py)")
            args.frozen_vae = str(Path(args.frozen_vae).resolve())
        options = dict(
            model=args.model,
            frames=args.frames,
            init=args.init,
            utd_ratio=args.utd_ratio,
            workers=args.workers,
            encode=args.encode,
            batch_size=args.batch_size,  # None: replay_buffer.batch_size (and not passed on to a --ref checkout)
        )
        if args.ref:
            from torchrl_vaenav.bench.train import compare

            if args.repeats < 1:
                parser.error(f"--repeats must be at least 1, got {args.repeats}")
            # the levers under test run in this checkout only; the reference runs its defaults (one env, encode
            # in main, TD3Loss, the VAE trained), so the ratio is against the reference as it trained
            this_only = dict(
                compile=args.compile,
                frozen_vae=args.frozen_vae,
                trunk=args.trunk,
                workers=options.pop("workers"),
                encode=options.pop("encode"),
            )
            result = compare(args.ref, repeats=args.repeats, this_only=this_only, **options)
        else:
            result = run(compile=args.compile, frozen_vae=args.frozen_vae, trunk=args.trunk, **options)
    elif args.what == "update" and args.compare_trunks is not None:
        from torchrl_vaenav.bench.update import compare_trunks
        from torchrl_vaenav.config import TrainConfig
        from torchrl_vaenav.models import resolve_trunk

        if resolve_trunk(args.model) != "shared" or args.compare_trunks < 1 or args.threads < 1:
            parser.error("--compare-trunks PAIRS (at least 1) times mobilenet's update: pass --model mobilenet")
        batch = TrainConfig().replay_buffer.batch_size if args.batch_size is None else args.batch_size
        result = compare_trunks(batch=batch, threads=args.threads, pairs=args.compare_trunks)
    elif args.what == "update":
        from torchrl_vaenav.bench.update import run
        from torchrl_vaenav.config import TrainConfig
        from torchrl_vaenav.models import MODELS

        batch = TrainConfig().replay_buffer.batch_size if args.batch_size is None else args.batch_size
        if args.model not in MODELS:
            parser.error(f"--model must be one of {list(MODELS)}, got {args.model!r}")
        if min(batch, args.threads, args.iters, args.repeats) < 1:
            parser.error(
                f"--batch-size, --threads, --iters and --repeats must be at least 1, got {batch}, {args.threads}, "
                f"{args.iters}, {args.repeats}"
            )
        if args.compile and MODELS[args.model].front not in ("identity", "lstm"):
            parser.error(f"--compile runs the losses of single, continuous and stm, got --model {args.model}")
        result = run(
            model=args.model,
            batch=batch,
            threads=args.threads,
            iters=args.iters,
            repeats=args.repeats,
            compile=args.compile,
            trunk=args.trunk,
        )
    elif args.what == "collect":
        from torchrl_vaenav.bench.collect import run

        if args.frames < 1 or args.workers < 1 or args.repeats < 1:
            parser.error("--frames, --workers and --repeats must be at least 1")
        result = run(model=args.model, frames=args.frames, workers=args.workers, repeats=args.repeats, ray=args.ray)
    elif args.what == "pilot":
        from torchrl_vaenav.bench.pilot import run

        if args.ticks < 1 or args.threads < 1:
            parser.error(f"--ticks and --threads must be at least 1, got {args.ticks} and {args.threads}")
        result = run(checkpoint=args.checkpoint, ticks=args.ticks, threads=args.threads)
    result = {"benchmark": args.what, "date": time.strftime("%Y-%m-%d"), "python": platform.python_version(), **result}
    if args.what == "env" and args.figure:
        from torchrl_vaenav.bench.env import soak_figure

        soak_figure(result, args.figure)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
