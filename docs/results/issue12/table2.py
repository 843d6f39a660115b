"""Table 2 (StreetLearn stand-in) with the feasibility columns, from the
sweep's per-seed results.

  python docs/results/issue12/table2.py DIR/summary.json [OUT.md]

DIR is an `experiments.sweep` workdir of the streetlearn sweep config
(small and medium, seeds 0-2). Prints (and with OUT.md writes) one
markdown row per subset: Plan2Vec's clean-v1 success per seed and mean,
the fraction of planned hops between true street neighbours, success
counting only walks whose every hop is one, and the baselines' success on
the same test pairs (means over seeds).
"""

import json
import os
import sys

import numpy as np

BASELINES = ("sptm_1step", "vae", "random", "sptm_full")


def table(rows):
  subsets = sorted({r["domain"] for r in rows},
                   key=lambda d: ("small", "medium").index(d.split("_")[-1]))
  head = ("| subset | seeds | Plan2Vec success (per seed; mean) | feasible "
          "hops (mean) | Plan2Vec, every hop feasible (per seed; mean) | "
          + " | ".join(BASELINES) + " | commit |")
  lines = [head, "|" + "---|" * (6 + len(BASELINES))]
  for subset in subsets:
    runs = sorted((r for r in rows if r["domain"] == subset),
                  key=lambda r: r["seed"])

    def per_seed(key, runs=runs):
      values = [r[key] for r in runs]
      return (" / ".join(f"{v:.3f}" for v in values)
              + f"; **{np.mean(values):.3f}**")

    base = " | ".join(
        f"{np.mean([r['baselines'][b] for r in runs]):.3f}"
        for b in BASELINES)
    commits = ", ".join(sorted({r["commit"][:7] for r in runs}))
    lines.append(
        f"| {subset.split('_')[-1]} | {','.join(str(r['seed']) for r in runs)}"
        f" | {per_seed('success_rate')} | "
        f"{np.mean([r['feasible_hop_fraction'] for r in runs]):.3f} | "
        f"{per_seed('feasible_success_rate')} | {base} | {commits} |")
  return "\n".join(lines) + "\n"


def main(summary_path, out=None):
  with open(summary_path) as f:
    rows = [r for r in json.load(f)["rows"] if r["method"] == "plan2vec"]
  text = table(rows)
  print(text, end="")
  if out:
    with open(out + ".tmp", "w") as f:
      f.write(text)
    os.replace(out + ".tmp", out)


if __name__ == "__main__":
  main(*sys.argv[1:])
