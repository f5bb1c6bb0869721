"""Time ``LiquidLayer.step`` per grid size and print the conservation errors (issue 13; not a test).

    python scripts/bench_surface_liquid.py [--steps 2000] [--repeat 5]

A tilted 12 cm patch, the jet sweeping a line and the suction tip following it, ``dt = 0.01 s`` (100 Hz control).
Per grid size: the best and the median of ``--repeat`` runs (us per step), for jet + suction and for flow only,
with and without the suspended-load transport, and the relative liquid / contamination balance errors at the end.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's surg_envs, not an installed one

from surg_envs.physiology.surface_liquid import LiquidLayer  # noqa: E402

PATCH = 0.12  # m


def _layer(n: int, carry: bool) -> tuple[LiquidLayer, np.ndarray]:
    layer = LiquidLayer.flat((n, n), PATCH / n, slope=(0.15, 0.05), carry_contaminant=carry)
    mask = np.zeros(layer.shape, bool)
    mask[n // 5: 4 * n // 5, n // 4: 3 * n // 4] = True
    layer.reset(np.random.default_rng(0), mask)
    return layer, mask


def _run(layer: LiquidLayer, steps: int, jet: bool, t0: int) -> float:
    start = time.perf_counter()
    for k in range(t0, t0 + steps):
        x = 0.03 + 0.06 * (0.5 + 0.5 * np.sin(0.01 * k))
        layer.step(0.01, jet=(x, 0.06, 2e-6) if jet else None, suction=(x - 0.01, 0.05) if jet else None)
    return (time.perf_counter() - start) / steps * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--sizes", type=int, nargs="+", default=[24, 48, 96])
    args = parser.parse_args()
    print(f"{'grid':>7} {'carry':>5} {'sub':>3} {'jet+suction best/median us':>28} {'flow only best/median us':>25}"
          f" {'liquid err':>10} {'contam err':>10}")
    for n in args.sizes:
        for carry in (True, False):
            layer, _ = _layer(n, carry)
            _run(layer, 200, True, 0)  # wet the patch first
            full = [_run(layer, args.steps, True, 200 + r * args.steps) for r in range(args.repeat)]
            flow = [_run(layer, args.steps, False, 0) for _ in range(args.repeat)]
            err_l, err_c = layer.conservation_error()
            print(f"{n:>3}x{n:<3} {carry!s:>5} {layer.substeps_for(0.01):>3} "
                  f"{min(full):>13.1f} / {np.median(full):<12.1f} {min(flow):>11.1f} / {np.median(flow):<11.1f}"
                  f" {err_l:>10.1e} {err_c:>10.1e}")


if __name__ == "__main__":
    main()
