"""Does torch's float32 product on this machine round by the input's memory alignment?

Usage::

    python benchmarks/mkl_alignment.py [--rows 4] [--inputs 31] [--outputs 8] [--trials 20]
    MKL_CBWR=COMPATIBLE python benchmarks/mkl_alignment.py     # MKL's reproducible mode, for contrast

Copies the same ``rows x inputs`` float32 matrix to 0, 4, 8, ..., 60 bytes past a 64-byte-aligned store and
multiplies it by the same weights with ``torch.nn.functional.linear`` (the actor's first layer at one
observation: 4 drones x 31 local inputs), ``--trials`` times with fresh random operands (weights times 40, as the
rescaling tests use). Prints, per offset, the largest difference in units in the last place from the product at
offset 0 over all trials. A non-zero row means the last bits depend on where the input lies (MKL's conditional
numerical reproducibility), which is why ``FrozenPolicy.predict`` copies an observation off a fresh array's 16-byte
alignment (docs/design.md#reproducibility).
"""

from __future__ import annotations

import argparse
import os

import numpy as np
import torch
from torch.nn import functional as F


def ulp_differences(rows: int, inputs: int, outputs: int, trials: int, seed: int = 0) -> dict[int, int]:
    """Byte offset -> the largest ulp difference from offset 0 over ``trials`` random products."""
    rng = np.random.default_rng(seed)
    worst = {offset: 0 for offset in range(0, 64, 4)}
    raw = np.zeros(rows * inputs + 64, dtype=np.float32)
    start = (-raw.ctypes.data % 64) // 4  # the first float of raw on a 64-byte boundary
    for _ in range(trials):
        values = rng.normal(size=rows * inputs).astype(np.float32)
        weight = torch.as_tensor(40.0 * rng.normal(size=(outputs, inputs)).astype(np.float32))
        bias = torch.as_tensor(40.0 * rng.normal(size=outputs).astype(np.float32))
        products = {}
        for offset in worst:
            view = raw[start + offset // 4: start + offset // 4 + rows * inputs]
            view[:] = values
            with torch.inference_mode():
                products[offset] = F.linear(torch.as_tensor(view).reshape(rows, inputs), weight, bias).numpy().copy()
        base = products[0].view(np.int32).astype(np.int64)
        for offset, product in products.items():
            worst[offset] = max(worst[offset], int(np.abs(product.view(np.int32).astype(np.int64) - base).max()))
    return worst


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", type=int, default=4)
    parser.add_argument("--inputs", type=int, default=31)
    parser.add_argument("--outputs", type=int, default=8)
    parser.add_argument("--trials", type=int, default=20)
    args = parser.parse_args(argv)
    for name in ("rows", "inputs", "outputs", "trials"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, {torch.backends.cpu.get_cpu_capability()}, MKL_CBWR="
          f"{os.environ.get('MKL_CBWR', '(unset)')}; {args.rows} x {args.inputs} by {args.inputs} -> {args.outputs}, "
          f"{args.trials} trials")
    for offset, ulps in ulp_differences(args.rows, args.inputs, args.outputs, args.trials).items():
        print(f"  input {offset:2d} bytes past 64-byte alignment: largest difference from offset 0 = {ulps} ulp")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
