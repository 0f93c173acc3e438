"""Export a trained checkpoint's perception and policy (encoder, state construction, actor) to ONNX and
with ``torch.export``, then check both against the checkpoint on random frames.

    python recipes/export.py runs/paper__stm__0/best.pt --out exported/stm
    # -> exported/stm.onnx and exported/stm.pt2, flown by torchrl_vaenav.deploy.Pilot
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from torchrl_vaenav.config import error_line
from torchrl_vaenav.deploy import Pilot, export_onnx, export_program


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("--out", type=Path, default=Path("exported/pilot"), help="path stem of the two files")
    parser.add_argument("--check-frames", type=int, default=20, help="random frames to compare (0: skip)")
    args = parser.parse_args(argv)
    try:
        if args.check_frames < 0:
            raise ValueError(f"--check-frames must be a non-negative integer, got {args.check_frames}")
        reference = Pilot.from_checkpoint(args.checkpoint)
    except ValueError as err:  # CheckpointError too: missing, corrupt, foreign or an invalid configuration
        print(f"error: {error_line(err)}", file=sys.stderr)
        return 2
    onnx_path = export_onnx(args.checkpoint, args.out.with_suffix(".onnx"))
    program_path = export_program(args.checkpoint, args.out.with_suffix(".pt2"))
    pilots = {"onnx": Pilot.from_onnx(onnx_path), "torch.export": Pilot.from_program(program_path)}
    rng = np.random.default_rng(0)
    worst = dict.fromkeys(pilots, 0.0)
    s = reference.spec
    for _ in range(args.check_frames):  # one flight of random frames: the history is exercised too
        frame = rng.integers(0, 256, (s.height, s.width, 3), dtype=np.uint8)
        imu = rng.normal(size=10).astype(np.float32)
        expected = reference.act(frame, imu)
        for name, pilot in pilots.items():
            worst[name] = max(worst[name], float(np.abs(pilot.act(frame, imu) - expected).max()))
    print(f"wrote {onnx_path} and {program_path} ({s.model}, {s.frames} frame(s), {s.width} x {s.height})")
    if args.check_frames:
        print(", ".join(f"{k}: max |action - torch| = {v:.2e}" for k, v in worst.items()))
    if any(v > 1e-4 for v in worst.values()):
        print("error: an exported graph disagrees with the checkpoint by more than 1e-4", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
