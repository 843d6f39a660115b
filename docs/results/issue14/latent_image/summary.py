"""A beyond folder's table from its beyond.json (made by experiments.beyond
--merge): per row, success, feasible-only and held-out-goal success with
their per-seed values, and seconds. DIR defaults to this file's folder.

  python docs/results/issue14/latent_image/summary.py [DIR] > DIR/summary.md
"""
import json
import os
import sys


def per_seed(rows, row, key):
  values = [r[key] for r in rows if r["head"] == row["head"]
            and r["objective"] == row["objective"]
            and r["planner"] == row["planner"] and r["latent"] == row["latent"]]
  return " / ".join("–" if v is None else f"{v:.3f}" for v in values)


def main(folder):
  with open(os.path.join(folder, "beyond.json")) as f:
    rows = json.load(f)
  with open(os.path.join(folder, "beyond_per_seed.json")) as f:
    seeds = json.load(f)
  seeds.sort(key=lambda r: r["seed"])
  print("| head, objective, planner | latent | seeds | success | "
        "feasible-only (per seed) | held-out goals (per seed) | seconds |")
  print("|---|---|---|---|---|---|---|")
  for row in sorted(rows, key=lambda r: (r["objective"], r["head"],
                                         r["planner"], r["latent"])):
    heldout = row["heldout_success"]
    heldout = "–" if heldout is None else (
        f"{heldout:.3f} ({per_seed(seeds, row, 'heldout_success')})")
    print(f"| {row['head']}, {row['objective']}, {row['planner']} | "
          f"{row['latent']} | {len(row['seeds'])} | {row['success']:.3f} | "
          f"{row['feasible_success']:.3f} "
          f"({per_seed(seeds, row, 'feasible_success')}) | {heldout} | "
          f"{row['seconds']:.0f} |")


if __name__ == "__main__":
  main(sys.argv[1] if len(sys.argv) > 1
       else os.path.dirname(os.path.abspath(__file__)))
