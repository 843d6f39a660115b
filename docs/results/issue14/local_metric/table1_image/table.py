"""The local-metric losses on the Table 1 image columns (10 000 frames,
seed 0), from the runs' results.json: `python table.py WORKROOT`
(WORKROOT/COLUMN_image_VARIANT/results.json; for c_maze also the first
runs' WORKROOT/VARIANT/results.json) prints the markdown table and copies
each results.json to runs/ beside this file; `python table.py` alone
re-makes the table from runs/."""
import itertools
import json
import os
import shutil
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
VARIANTS = {"smooth_l1": "regression (smooth L1, today)", "nce": "NCE",
            "infonce_rank": "InfoNCE, graph by rank"}
COLUMNS = ("c_maze", "table", "open_room")


def main(argv):
  runs = os.path.join(HERE, "runs")
  if len(argv) > 1:
    os.makedirs(runs, exist_ok=True)
    for column in COLUMNS:
      for variant in VARIANTS:
        names = [f"{column}_image_{variant}"]
        if column == "c_maze":
          names.append(variant)
        for name in names:
          src = os.path.join(argv[1], name, "results.json")
          if os.path.exists(src):
            shutil.copy(src, os.path.join(
                runs, f"{column}_image_{variant}.json"))
            break
  print("| column | local metric | graph (radius, K) | held-out accuracy | "
        "graph edges | strong components | success | feasible-only "
        "success | feasible hops | held-out goals | seconds | commit |")
  print("|---|---|---|---|---|---|---|---|---|---|---|---|")
  for column, (variant, name) in itertools.product(COLUMNS, VARIANTS.items()):
    path = os.path.join(runs, f"{column}_image_{variant}.json")
    if not os.path.exists(path):
      continue
    with open(path) as f:
      r = json.load(f)
    g, c = r["graph"], r["config"]["graph"]
    heldout = r.get("heldout_success_rate")
    print(f"| {column} image | {name} | {c['radius']:g}, "
          f"{c['num_neighbors']} | {r['local_metric']['accuracy']:.3f} | "
          f"{g['edges']} | {g['strong_components']} | "
          f"{r['success_rate']:.3f} | {r['feasible_success_rate']:.3f} | "
          f"{r['feasible_hop_fraction']:.3f} | "
          f"{'–' if heldout is None else f'{heldout:.3f}'} | "
          f"{r['timings_s']['total']:.0f} | {r['commit'][:7]} |")


if __name__ == "__main__":
  main(sys.argv)
