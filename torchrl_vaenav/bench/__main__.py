"""``python -m torchrl_vaenav.bench {env,vae} ...``: benchmarks that print JSON."""

from __future__ import annotations

import argparse
import json
import platform
import time


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m torchrl_vaenav.bench", description=__doc__)
    sub = parser.add_subparsers(dest="what", required=True)
    env = sub.add_parser("env", help="env steps/s against the bare render rate; memory over a long run")
    env.add_argument("--steps", type=int, default=3000, help="steps per throughput measurement")
    env.add_argument("--soak-steps", type=int, default=20000, help="steps of the memory run")
    env.add_argument("--workers", type=int, default=2, help="ParallelEnv workers")
    vae = sub.add_parser("vae", help="VAE encode and update times")
    vae.add_argument("--repeats", type=int, default=7, help="timed repeats per figure (the median is printed)")
    args = parser.parse_args(argv)
    if args.what == "env":
        from torchrl_vaenav.bench.env import run

        for name in ("steps", "soak_steps", "workers"):
            if getattr(args, name) < 1:
                parser.error(f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}")
        result = run(steps=args.steps, soak_steps=args.soak_steps, workers=args.workers)
    elif args.what == "vae":
        from torchrl_vaenav.bench.vae import run

        if args.repeats < 1:
            parser.error(f"--repeats must be at least 1, got {args.repeats}")
        result = run(repeats=args.repeats)
    result = {"benchmark": args.what, "date": time.strftime("%Y-%m-%d"), "python": platform.python_version(), **result}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
