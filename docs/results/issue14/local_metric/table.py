"""The local-metric losses on StreetLearn medium, per seed and mean, from
the runs' results.json (runs/) and today's regression rows of
../beyond/beyond_per_seed.json (same seeds; seed 0 rerun here too).

  python table.py
"""
import json
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
KEYS = ("success_rate", "feasible_success_rate", "feasible_hop_fraction")


def _fmt(values):
  return " / ".join(f"{x:.3f}" for x in values) + f"; **{np.mean(values):.3f}**"


def main():
  rows = {}
  for name in sorted(os.listdir(os.path.join(HERE, "runs"))):
    with open(os.path.join(HERE, "runs", name)) as f:
      r = json.load(f)
    loss = r["config"]["local_metric"]["loss"]
    rows.setdefault(loss, {})[r["config"]["seed"]] = (
        [r[k] for k in KEYS] + [r["local_metric"]["accuracy"],
                                r["graph"]["edges"], r["commit"][:7]])
  with open(os.path.join(HERE, "..", "beyond", "beyond_per_seed.json")) as f:
    beyond = json.load(f)
  today = {r["seed"]: r for r in beyond if r["column"] == "streetlearn_medium"
           and (r["head"], r["objective"], r["planner"]) == (
               "l2", "value_iteration", "greedy") and r["latent"] == 64}
  print("| local metric | seeds | success (per seed; mean) | feasible hops "
        "(mean) | feasible-only success (per seed; mean) | held-out "
        "accuracy (mean) | graph edges (seed 0) | commit |")
  print("|---|---|---|---|---|---|---|---|")
  for loss, by_seed in rows.items():
    if loss == "smooth_l1":
      seed0 = by_seed[0]
      same = [seed0[0], seed0[1]] == [today[0]["success"],
                                      today[0]["feasible_success"]]
      print(f"<!-- smooth_l1 seed 0 rerun: {seed0[0]} / {seed0[1]}, equal to "
            f"beyond's row: {same} -->")
      by_seed = {s: [r["success"], r["feasible_success"],
                     r["feasible_hop_fraction"], None, None, "2e55ba3"]
                 for s, r in today.items()}
      by_seed[0][3:5] = seed0[3:5]
    seeds = sorted(by_seed)
    col = [[by_seed[s][i] for s in seeds] for i in range(6)]
    acc = [a for a in col[3] if a is not None]
    print(f"| {loss} | {','.join(map(str, seeds))} | {_fmt(col[0])} | "
          f"{np.mean(col[2]):.3f} | {_fmt(col[1])} | "
          f"{np.mean(acc):.3f} | {by_seed[0][4]} | "
          f"{', '.join(sorted(set(col[5])))} |")


if __name__ == "__main__":
  main()
