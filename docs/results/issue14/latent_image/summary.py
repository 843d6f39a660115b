"""The latent sweep's table from beyond.json (made by experiments.beyond
--merge): per latent, success, feasible-only and held-out-goal success
with their per-seed values, and seconds.

  python docs/results/issue14/latent_image/summary.py > docs/results/issue14/latent_image/summary.md
"""
import json
import os

HERE = os.path.dirname(os.path.abspath(__file__))


def per_seed(rows, row, key):
  values = [r[key] for r in rows if r["objective"] == row["objective"]
            and r["planner"] == row["planner"] and r["latent"] == row["latent"]]
  return " / ".join(f"{v:.3f}" for v in values)


def main():
  with open(os.path.join(HERE, "beyond.json")) as f:
    rows = json.load(f)
  with open(os.path.join(HERE, "beyond_per_seed.json")) as f:
    seeds = json.load(f)
  seeds.sort(key=lambda r: r["seed"])
  print("| head, objective, planner | latent | seeds | success | "
        "feasible-only (per seed) | held-out goals (per seed) | seconds |")
  print("|---|---|---|---|---|---|---|")
  for row in sorted(rows, key=lambda r: (r["objective"], r["latent"])):
    print(f"| {row['head']}, {row['objective']}, {row['planner']} | "
          f"{row['latent']} | {len(row['seeds'])} | {row['success']:.3f} | "
          f"{row['feasible_success']:.3f} "
          f"({per_seed(seeds, row, 'feasible_success')}) | "
          f"{row['heldout_success']:.3f} "
          f"({per_seed(seeds, row, 'heldout_success')}) | "
          f"{row['seconds']:.0f} |")


if __name__ == "__main__":
  main()
