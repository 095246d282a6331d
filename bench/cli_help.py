"""`--help` time of every entry point, against the bare interpreter measured in the same run.

    python bench/cli_help.py [--repeat 5]
    python bench/cli_help.py --smoke     # one repeat: seconds, CI runs it so that it cannot rot

For each entry point: the median wall time of `python -m <module> --help` over the repeats, the
ratio to `python -c pass` (interpreter start-up, the floor), and whether torch or lerobot was
imported before the help was printed (from `python -X importtime`). The target is < 2 s each.
As a reference the run also times `python -c "import torch"` (what a help that imports torch
would at least cost).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

from dexroam_train.__main__ import ENTRY_MODULES as ENTRY_POINTS

HEAVY = ("torch", "lerobot", "transformers")
TARGET_S = 2.0


def wall(cmd: list[str], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def heavy_imports(module: str) -> list[str]:
    """Top-level heavy packages `--help` imported (lines of `-X importtime` naming the package)."""
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", module, "--help"],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    names = {line.rsplit("|", 1)[-1].strip() for line in proc.stderr.splitlines() if "|" in line}
    return [h for h in HEAVY if h in names]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--smoke", action="store_true", help="--repeat 1 (its figures: one sample)")
    args = ap.parse_args()
    if args.smoke:
        args.repeat = 1
    floor = wall([sys.executable, "-c", "pass"], args.repeat)
    torch_ref = wall([sys.executable, "-c", "import torch"], max(1, args.repeat // 2))
    print(
        f"baseline: python -c pass {floor:.3f} s; python -c 'import torch' {torch_ref:.3f} s "
        f"(median of {args.repeat})"
    )
    print(f"{'entry point':32s} {'--help s':>9s} {'x floor':>8s} {'< 2 s':>6s}  heavy imports")
    worst = 0.0
    for module in ENTRY_POINTS:
        t = wall([sys.executable, "-m", module, "--help"], args.repeat)
        worst = max(worst, t)
        heavy = heavy_imports(module)
        print(
            f"python -m {module:22s} {t:9.3f} {t / floor:8.1f} {'yes' if t < TARGET_S else 'NO':>6s}  "
            f"{', '.join(heavy) or 'none'}"
        )
    print(f"slowest --help {worst:.3f} s = {worst / torch_ref:.2f} x the torch import alone")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
