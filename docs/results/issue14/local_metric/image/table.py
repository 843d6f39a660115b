"""The local-metric losses on the image column (image_1000_heldout, seed 0):
the NCE and InfoNCE runs (nce/, infonce/, infonce_rank/: beyond folders
holding each run's results.json) against the regression runs of
../../beyond/runs (seed 0). A (loss, Φ) pair that was not run is left out.

  python table.py
"""
import json
import os

HERE = os.path.dirname(os.path.abspath(__file__))
COLUMN, SEED = "image_1000_heldout", 0
COMBOS = ("l2-value_iteration", "l2-expectile")
SOURCES = (("smooth_l1", os.path.join(HERE, "..", "..", "beyond", "runs")),
           ("nce", os.path.join(HERE, "nce")),
           ("infonce", os.path.join(HERE, "infonce")),
           ("infonce", os.path.join(HERE, "infonce_rank")))


def main():
  print("| local metric | graph (radius, K) | Φ | held-out accuracy | graph "
        "edges | strong components | planner | success | feasible-only "
        "success | feasible hops | held-out goals | commit |")
  print("|---|---|---|---|---|---|---|---|---|---|---|---|")
  for loss, root in SOURCES:
    for combo in COMBOS:
      path = os.path.join(root, COLUMN, f"seed{SEED}", combo, "results.json")
      if not os.path.exists(path):
        continue
      with open(path) as f:
        r = json.load(f)
      assert r["config"]["local_metric"]["loss"] == loss, path
      g = r["config"]["graph"]
      for planner in ("greedy", "subgoal"):
        p = r["planners"][planner]
        print(f"| {loss} | {g['radius']:g}, {g['num_neighbors']} | {combo} | "
              f"{r['local_metric']['accuracy']:.3f} | {r['graph']['edges']} | "
              f"{r['graph']['strong_components']} | {planner} | "
              f"{p['success_rate']:.3f} | {p['feasible_success_rate']:.3f} | "
              f"{p['feasible_hop_fraction']:.3f} | "
              f"{p['heldout_success_rate']:.3f} | {r['commit'][:7]} |")


if __name__ == "__main__":
  main()
