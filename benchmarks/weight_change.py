"""Thesis Figure 6.10: ||beta_t - beta_0|| over 100 updates, EQLM vs RMSprop (1e-5, 1e-4).

    python benchmarks/weight_change.py [--quick] [--out DIR]

Writes DIR/weight_change.csv (every run, step and method) and DIR/weight_change.png.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from agents.weight_change import plot_weight_change, weight_change_study


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--out", type=Path, default=Path("runs/weight-change"))
    args = p.parse_args()
    frame = weight_change_study(
        runs=2 if args.quick else 8,
        steps=20 if args.quick else 100,
        hidden=(64, 64, 64) if args.quick else (300, 200, 300),
    )
    args.out.mkdir(parents=True, exist_ok=True)
    frame.to_csv(args.out / "weight_change.csv", index=False)
    plot_weight_change(frame, args.out / "weight_change.png")
    final = frame[frame.step == frame.step.max()].groupby("method")["norm"].agg(["mean", "std"])
    print(final.to_markdown())
    print(f"wrote {args.out}/weight_change.csv and .png")


if __name__ == "__main__":
    main()
