"""The local-metric losses, and the graph's radius, on the rope column
(seed 0, today's Φ: l2 + value iteration): one beyond folder per variant
under ROOT (default: the runs copied next to this file), each holding
rope/seed0/l2-value_iteration/results.json.

  python table.py [ROOT] > table.md
"""
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
VARIANTS = (("smooth_l1", "regression (smooth L1, today)"),
            ("smooth_l1_radius05", "regression, one-poke radius"),
            ("nce", "NCE"),
            ("infonce", "InfoNCE"),
            ("infonce_rank", "InfoNCE by rank"))
PLANNERS = ("greedy", "lookahead", "subgoal", "astar")


def main():
  root = sys.argv[1] if len(sys.argv) > 1 else os.path.join(HERE, "runs")
  print("| local metric | graph (radius, K) | held-out accuracy (same / "
        "near / far) | graph edges | mean degree | strong components | "
        "planner | success | feasible-only success | feasible hops | "
        "seconds | commit |")
  print("|---|---|---|---|---|---|---|---|---|---|---|---|")
  for name, label in VARIANTS:
    path = os.path.join(root, name, "rope", "seed0", "l2-value_iteration",
                        "results.json")
    if not os.path.exists(path):
      continue
    with open(path) as f:
      r = json.load(f)
    g, lm, graph = r["config"]["graph"], r["local_metric"], r["graph"]
    for planner in PLANNERS:
      p = r["planners"][planner]
      print(f"| {label} | {g['radius']:g}, {g['num_neighbors']} | "
            f"{lm['accuracy']:.3f} ({lm['same']:.3f} / {lm['near']:.3f} / "
            f"{lm['far']:.3f}) | {graph['edges']} | "
            f"{graph['mean_degree']:.1f} | {graph['strong_components']} | "
            f"{planner} | {p['success_rate']:.3f} | "
            f"{p['feasible_success_rate']:.3f} | "
            f"{p['feasible_hop_fraction']:.3f} | "
            f"{r['timings_s']['total']:.0f} | {r['commit'][:7]} |")


if __name__ == "__main__":
  main()
