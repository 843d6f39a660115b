"""The local-metric losses on the image column (image_1000_heldout, seed 0):
NCE and InfoNCE runs (nce/, infonce/: beyond folders, each run's
results.json) against the regression runs of ../../beyond/runs (seed 0).

  python table.py
"""
import json
import os

HERE = os.path.dirname(os.path.abspath(__file__))
COLUMN, SEED = "image_1000_heldout", 0
COMBOS = ("l2-value_iteration", "l2-expectile")


def _run(root, combo):
  path = os.path.join(root, COLUMN, f"seed{SEED}", combo, "results.json")
  with open(path) as f:
    return json.load(f)


def main():
  sources = {"smooth_l1": os.path.join(HERE, "..", "..", "beyond", "runs"),
             "nce": os.path.join(HERE, "nce"),
             "infonce": os.path.join(HERE, "infonce")}
  print("| local metric | Φ (head-objective) | held-out accuracy | graph edges "
        "| planner | success | feasible-only success | feasible hops | "
        "held-out goals | commit |")
  print("|---|---|---|---|---|---|---|---|---|---|")
  for loss, root in sources.items():
    for combo in COMBOS:
      r = _run(root, combo)
      assert r["config"]["local_metric"]["loss"] == loss, (loss, combo)
      for planner in ("greedy", "subgoal"):
        p = r["planners"][planner]
        print(f"| {loss} | {combo} | {r['local_metric']['accuracy']:.3f} | "
              f"{r['graph']['edges']} | {planner} | {p['success_rate']:.3f} | "
              f"{p['feasible_success_rate']:.3f} | "
              f"{p['feasible_hop_fraction']:.3f} | "
              f"{p.get('heldout_success_rate', float('nan')):.3f} | "
              f"{r['commit'][:7]} |")


if __name__ == "__main__":
  main()
