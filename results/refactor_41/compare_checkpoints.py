"""Print every difference between two training checkpoints: python compare_checkpoints.py A.pt B.pt

Tensors (weights, optimiser moments, generator states) are compared exactly; the digest, the timing, the
training seconds and the replay buffer dump's name are left out (they differ from run to run by nature).
"""

import sys

import torch

SKIPPED = ("sha256", "timing", "train_seconds", "dump")


def walk(a, b, path: str = "") -> None:
    if any(part in path for part in SKIPPED):
        return
    if isinstance(a, dict):
        for k in sorted(set(a) | set(b), key=str):
            if k not in a or k not in b:
                print("key only on one side:", f"{path}/{k}")
            else:
                walk(a[k], b[k], f"{path}/{k}")
    elif torch.is_tensor(a):
        if not torch.equal(a, b):
            print("tensor differs:", path)
    elif isinstance(a, list | tuple):
        if len(a) != len(b):
            print("length differs:", path)
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            walk(x, y, f"{path}[{i}]")
    elif a != b:
        print("differs:", path, repr(a)[:80], repr(b)[:80])


if __name__ == "__main__":
    first, second = (torch.load(p, weights_only=False) for p in sys.argv[1:3])
    walk(first, second)
    print("compared", sys.argv[1], sys.argv[2])
