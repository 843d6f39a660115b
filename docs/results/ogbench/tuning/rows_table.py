"""Markdown rows of OGBench validation tuning (goals from -val.npz).

  python docs/results/ogbench/tuning/rows_table.py DIR/tuning.jsonl ...
"""

import json
import sys


def main(paths):
  print("| training (workdir) | commit | test-time settings | goals | "
        "validation episodes | validation seed | validation success |")
  print("|---|---|---|---|---|---|---|")
  for path in paths:
    name = path.split("workdirs/ogbench/")[-1].rsplit("/tuning.jsonl")[0]
    with open(path) as f:
      for line in f:
        row = json.loads(line)
        for v in row["validation"].values():
          if v.get("goals") != "val_file":
            continue
          sets = ", ".join(f"{k}={val}" for k, val in row["settings"].items())
          print(f"| {name} | {row['commit'][:7]} | {sets} | {v['goals']} | "
                f"{v['episodes']} | {v['seed']} | {v['success_rate']:.3f} |")


if __name__ == "__main__":
  main(sys.argv[1:])
