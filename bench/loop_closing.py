"""Loop closing against the Map Aggregator (5.2.3, table 5.6, fig. 5.18): per seeded path,
the scans a loop close adjusted, their true position error before and after, and the
aggregator's map (agreement with the floor, error level) and the robot's revenue
before and after the updated submissions.

    .venv/bin/python bench/loop_closing.py [--seeds 8] [--moves 350]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from agora.deploy.loop_experiment import close_a_loop


def main(seeds: int, moves: int) -> None:
    header = (f"{'seed':>4} {'maps':>5} {'scans':>6} {'err before cm':>14} {'err after cm':>13} "
              f"{'reduction cm':>13} {'agree before':>13} {'agree after':>12} {'map err before':>15} "
              f"{'map err after':>14} {'revenue +%':>11}")
    print(header)
    rows = []
    started = time.perf_counter()
    for seed in range(seeds):
        r = close_a_loop(seed, moves=moves)
        before_cm = 100 * r.scans["scan_error_before_adjustment_m"]
        after_cm = 100 * r.scans["scan_error_adjusted_m"]
        gain = 100 * (r.after["revenue"] / r.before["revenue"] - 1) if r.before["revenue"] else 0.0
        row = (len(r.sold), r.scans["scans_adjusted"], before_cm, after_cm, before_cm - after_cm,
               r.before["occupancy_agreement"], r.after["occupancy_agreement"], r.before["avg_map_error"],
               r.after["avg_map_error"], gain)
        rows.append(row)
        print(f"{seed:>4} {row[0]:>5} {row[1]:>6.0f} {row[2]:>14.2f} {row[3]:>13.2f} {row[4]:>13.2f} "
              f"{row[5]:>13.3f} {row[6]:>12.3f} {row[7]:>15.2f} {row[8]:>14.2f} {row[9]:>11.1f}")
    m = np.mean(np.array(rows, dtype=float), axis=0)
    print(f"{'mean':>4} {m[0]:>5.1f} {m[1]:>6.0f} {m[2]:>14.2f} {m[3]:>13.2f} {m[4]:>13.2f} "
          f"{m[5]:>13.3f} {m[6]:>12.3f} {m[7]:>15.2f} {m[8]:>14.2f} {m[9]:>11.1f}")
    print(f"({seeds} paths of {moves} moves in {time.perf_counter() - started:.1f} s)")
    print("thesis (table 5.2): 17.99 -> 9.65 cm along paths; (table 5.6): 29-34 scans per loop close, "
          "some loops worse (fig. 5.18)")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--moves", type=int, default=350)
    args = parser.parse_args()
    main(args.seeds, args.moves)
