"""Table of sweep.sh's runs: one row per (obs, seed, refresh period).

  python docs/results/issue13/refresh_period/summarize.py OUT_DIR
"""
import glob
import json
import os
import re
import sys

rows = []
for path in glob.glob(os.path.join(sys.argv[1], "*.json")):
  m = re.search(r"(\w+)_seed(\d+)_refresh(\d+)\.json$", path)
  with open(path) as f:
    r = json.load(f)
  rows.append((m.group(1), int(m.group(2)), int(m.group(3)), r))
rows.sort(key=lambda t: t[:3])
print("| obs | seed | refresh_every | Plan2Vec s | success | held-out | "
      "feasible-only | path ratio | rank corr. |")
print("|" + "---|" * 9)
for obs, seed, period, r in rows:
  held = r.get("heldout_success_rate")
  print(f"| {obs} | {seed} | {period} | {r['timings_s']['plan2vec']:.1f} | "
        f"{r['success_rate']:.3f} | "
        f"{'–' if held is None else f'{held:.3f}'} | "
        f"{r['feasible_success_rate']:.3f} | {r['path_ratio']:.3f} | "
        f"{r['rank_correlation']:.4f} |")
