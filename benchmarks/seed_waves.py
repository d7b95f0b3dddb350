"""What seed waves cost: 8 seeds of one trial batched at once against 2, 4 or 8 waves.

    python benchmarks/seed_waves.py [--quick] [--json FILE]

``[parallel] seed_waves = W`` runs a trial's seeds in W waves one after the other (the
``wilcoxon`` pruner decides between them), so a wave batches 8 / W seeds where one task
would batch all 8. This measures the seed-steps/s of the batched DQN at K = 8, 4, 2 and 1
seeds on one core (reward-optimised set, shaped state, learning started), the same trainer
as benchmarks/dqn_throughput.py, and the cost of each wave count relative to one wave.
"""

from __future__ import annotations

import torch
from _common import machine, parser, write_json
from dqn_throughput import ours

SEEDS = 8


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    torch.set_num_threads(1)
    repeats = args.repeats or (3 if args.quick else 5)
    steps = 400 if args.quick else 2000
    total = {}
    for waves in (1, 2, 4, 8):
        k = SEEDS // waves
        total[waves] = k * ours(k, steps, repeats)  # seed-steps/s of one wave's batch
    write_json(
        args.json,
        {
            "machine": machine(),
            "repeats": repeats,
            "steps_per_repeat": steps,
            **{f"seed_steps_per_s_waves_{w}": v for w, v in total.items()},
            **{f"cost_waves_{w}_vs_1": total[1] / v for w, v in total.items() if w > 1},
        },
    )


if __name__ == "__main__":
    main()
