"""The lane net on the CPU: inference frames/s at batch 1, training steps/s at batch 10.

``python benchmarks/bench_lanecost.py [channels]`` prints a table and writes
``benchmarks/results/lanecost.json``. Each case runs with ``torch.set_num_threads(1)`` and ``(2)``;
two threads only help where the process may use two cores (``taskset -c 0,1``). Inputs are random
frames (the speed does not depend on the pixels); a training step is forward, L1 over every pixel,
backward and an Adam update, as in ``LaneCostModule``.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from twopoint.atomic import write_json
from twopoint.models.lanecost.model import LaneCostConfig, LaneCostNet, flops, parameter_count


def _rate(fn: Callable[[], object], seconds: float, warmup: int = 3) -> tuple[float, int]:
    """Calls per second of ``fn`` over about ``seconds`` (median of 3 chunks), and the calls made."""
    for _ in range(warmup):
        fn()
    rates, calls = [], 0
    for _ in range(3):
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds / 3 or n < 2:
            fn()
            n += 1
        rates.append(n / (time.perf_counter() - t0))
        calls += n
    return float(np.median(rates)), calls


def main(channels: int = LaneCostConfig.channels, seconds: float = 6.0) -> list[dict[str, object]]:
    cfg = LaneCostConfig(channels=channels)
    torch.manual_seed(0)
    net = LaneCostNet(cfg)
    params, gflops = parameter_count(net), flops(net) / 1e9
    x1 = torch.rand(1, 3, 128, 160)
    x10, y10 = torch.rand(10, 3, 128, 160), torch.rand(10, 1, 128, 160)
    rows: list[dict[str, object]] = []
    for threads in (1, 2):
        torch.set_num_threads(threads)
        net.eval()

        def infer() -> None:
            with torch.inference_mode():
                net(x1)

        hz, n = _rate(infer, seconds)
        rows.append({"case": "inference, batch 1", "threads": threads, "per_s": hz, "calls": n})

        train_net = LaneCostNet(cfg).train()
        opt = torch.optim.Adam(train_net.parameters(), lr=1e-3)

        def step(net: torch.nn.Module = train_net, opt: torch.optim.Optimizer = opt) -> None:
            opt.zero_grad(set_to_none=True)
            F.l1_loss(net(x10), y10).backward()
            opt.step()

        sps, n = _rate(step, seconds, warmup=2)
        rows.append(
            {"case": "training step, batch 10", "threads": threads, "per_s": sps, "calls": n}
        )

    print(f"LaneCostNet {cfg}: {params} parameters, {gflops:.3f} GFLOPs/frame")
    print(f"{'case':<26} {'threads':>7} {'per s':>9} {'ms':>8}")
    for r in rows:
        per_s = float(r["per_s"])  # type: ignore[arg-type]
        print(f"{r['case']:<26} {r['threads']:>7} {per_s:>9.1f} {1000 / per_s:>8.2f}")
    out = Path(__file__).parent / "results" / "lanecost.json"
    write_json(
        out,
        {
            "benchmark": "bench_lanecost",
            "python": platform.python_version(),
            "torch": torch.__version__,
            "machine": platform.machine(),
            "processor": platform.processor(),
            "cpu_affinity": sorted(os.sched_getaffinity(0)),
            "load_average_1min": os.getloadavg()[0],
            "net": {**cfg.__dict__, "parameters": params, "gflops_per_frame": gflops},
            "rows": rows,
        },
    )
    print(f"-> {out}")
    return rows


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:2]))
