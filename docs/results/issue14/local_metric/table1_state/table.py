"""The local-metric losses on the Table 1 state columns (seed 0), from the
runs' results.json: `python table.py WORKROOT` prints the markdown table
and copies each results.json to runs/ beside this file (once copied,
`python table.py` alone re-makes the table from runs/)."""
import json
import os
import shutil
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
LAYOUTS = ("c_maze", "table", "open_room")
VARIANTS = {"smooth_l1": "regression (smooth L1, today)",
            "nce": "NCE", "infonce": "InfoNCE",
            "infonce_rank": "InfoNCE, graph by rank"}


def main(argv):
  runs = os.path.join(HERE, "runs")
  if len(argv) > 1:
    os.makedirs(runs, exist_ok=True)
    for layout in LAYOUTS:
      for variant in VARIANTS:
        src = os.path.join(argv[1], f"{layout}_{variant}", "results.json")
        if os.path.exists(src):
          shutil.copy(src, os.path.join(runs, f"{layout}_{variant}.json"))
  print("| column | local metric | graph (radius, K) | held-out accuracy | "
        "graph edges | components | success | feasible-only success | "
        "feasible hops | path ratio | seconds | commit |")
  print("|---|---|---|---|---|---|---|---|---|---|---|---|")
  for layout in LAYOUTS:
    for variant, name in VARIANTS.items():
      path = os.path.join(runs, f"{layout}_{variant}.json")
      if not os.path.exists(path):
        continue
      with open(path) as f:
        r = json.load(f)
      g, c = r["graph"], r["config"]["graph"]
      print(f"| {layout} state | {name} | {c['radius']:g}, "
            f"{c['num_neighbors']} | {r['local_metric']['accuracy']:.3f} | "
            f"{g['edges']} | {g['components']} | {r['success_rate']:.3f} | "
            f"{r['feasible_success_rate']:.3f} | "
            f"{r['feasible_hop_fraction']:.3f} | {r['path_ratio']:.3f} | "
            f"{r['timings_s']['total']:.0f} | {r['commit'][:7]} |")


if __name__ == "__main__":
  main(sys.argv)
