"""The local-metric losses on four rooms from images (10 000 frames,
today's Φ: l2 + value iteration): beyond folders under ROOT (default: the
runs copied next to this file) named LOSS (seed 0) or LOSS_sS (seed S),
each holding COLUMN/seedS/l2-value_iteration/results.json (COLUMN
four_rooms_image here; ../table_image/table.py calls `main` with its own).
Prints the per-run rows, then the mean over each loss's seeds.

  python table.py [ROOT] > table.md
"""
import glob
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
LABELS = {"smooth_l1": "regression (smooth L1, today)", "nce": "NCE",
          "infonce_rank": "InfoNCE by rank"}
PLANNERS = ("greedy", "lookahead", "subgoal", "astar")


def runs(root, column="four_rooms_image"):
  """{loss: [(seed, results)]}, in LABELS order."""
  found = {name: [] for name in LABELS}
  for path in sorted(glob.glob(os.path.join(
      root, "*", column, "seed*", "l2-value_iteration", "results.json"))):
    folder = path[len(root):].strip(os.sep).split(os.sep)[0]
    name = folder.rsplit("_s", 1)[0] if folder[-3:-1] == "_s" else folder
    seed = int(path.split(os.sep)[-3][len("seed"):])
    with open(path) as f:
      found[name].append((seed, json.load(f)))
  return {k: sorted(v, key=lambda x: x[0]) for k, v in found.items() if v}


def main(argv, here=HERE, column="four_rooms_image"):
  root = argv[1] if len(argv) > 1 else os.path.join(here, "runs")
  table = runs(root, column)
  print("| local metric | seed | graph (radius, K) | held-out accuracy "
        "(same / near / far) | graph edges | strong components | planner | "
        "success | feasible-only success | feasible hops | held-out goals "
        "| seconds | commit |")
  print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
  for name, items in table.items():
    for seed, r in items:
      g, lm, graph = r["config"]["graph"], r["local_metric"], r["graph"]
      for planner in PLANNERS:
        p = r["planners"][planner]
        print(f"| {LABELS[name]} | {seed} | {g['radius']:g}, "
              f"{g['num_neighbors']} | {lm['accuracy']:.3f} "
              f"({lm['same']:.3f} / {lm['near']:.3f} / {lm['far']:.3f}) | "
              f"{graph['edges']} | {graph['strong_components']} | "
              f"{planner} | {p['success_rate']:.3f} | "
              f"{p['feasible_success_rate']:.3f} | "
              f"{p['feasible_hop_fraction']:.3f} | "
              f"{p['heldout_success_rate']:.3f} | "
              f"{r['timings_s']['total']:.0f} | {r['commit'][:7]} |")
  print()
  print("| local metric | seeds | planner | success | feasible-only success "
        "(per seed) | held-out goals | seconds |")
  print("|---|---|---|---|---|---|---|")
  for name, items in table.items():
    seeds = ", ".join(str(s) for s, _ in items)
    for planner in PLANNERS:
      per = [r["planners"][planner] for _, r in items]
      feasible = [p["feasible_success_rate"] for p in per]
      print(f"| {LABELS[name]} | {seeds} | {planner} | "
            f"{np.mean([p['success_rate'] for p in per]):.3f} | "
            f"{np.mean(feasible):.3f} ("
            f"{' / '.join(f'{x:.3f}' for x in feasible)}) | "
            f"{np.mean([p['heldout_success_rate'] for p in per]):.3f} | "
            f"{np.mean([r['timings_s']['total'] for _, r in items]):.0f} |")


if __name__ == "__main__":
  main(sys.argv)
