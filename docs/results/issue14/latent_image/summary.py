"""A beyond folder's table from its beyond.json (made by experiments.beyond
--merge): per row, success, feasible-only and held-out-goal success with
their per-seed values, and seconds. DIR defaults to this file's folder.
A folder of several columns gets a column cell first.

  python docs/results/issue14/latent_image/summary.py [DIR] > DIR/summary.md
"""
import json
import os
import sys

KEY = ("column", "head", "objective", "planner", "latent")


def per_seed(rows, row, key):
  values = [r[key] for r in rows if all(r[k] == row[k] for k in KEY)]
  return " / ".join("–" if v is None else f"{v:.3f}" for v in values)


def main(folder):
  with open(os.path.join(folder, "beyond.json")) as f:
    rows = json.load(f)
  with open(os.path.join(folder, "beyond_per_seed.json")) as f:
    seeds = json.load(f)
  seeds.sort(key=lambda r: r["seed"])
  several = len({r["column"] for r in rows}) > 1
  first = "| column " if several else ""
  print(first + "| head, objective, planner | latent | seeds | success | "
        "feasible-only (per seed) | held-out goals (per seed) | seconds |")
  print("|---" * (8 if several else 7) + "|")
  for row in sorted(rows, key=lambda r: (r["column"], r["objective"],
                                         r["head"], r["planner"],
                                         r["latent"])):
    heldout = row["heldout_success"]
    heldout = "–" if heldout is None else (
        f"{heldout:.3f} ({per_seed(seeds, row, 'heldout_success')})")
    column = f"| {row['column']} " if several else ""
    print(f"{column}| {row['head']}, {row['objective']}, {row['planner']} | "
          f"{row['latent']} | {len(row['seeds'])} | {row['success']:.3f} | "
          f"{row['feasible_success']:.3f} "
          f"({per_seed(seeds, row, 'feasible_success')}) | {heldout} | "
          f"{row['seconds']:.0f} |")


if __name__ == "__main__":
  main(sys.argv[1] if len(sys.argv) > 1
       else os.path.dirname(os.path.abspath(__file__)))
