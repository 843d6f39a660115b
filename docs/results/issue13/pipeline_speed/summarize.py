"""Table of back_to_back.sh's results: wall time, stage times, compile."""
import json
import os
import sys


def load(path):
  with open(path) as f:
    return json.load(f)


out = sys.argv[1]
header = ("| obs | commit | wall s | pipeline total s | XLA compile s | "
          "trace s | local metric s | graph s | Plan2Vec s | baselines s | "
          "eval s | success |")
rows = [header, "|" + "---|" * 12]
for obs in ("state", "image"):
  if not os.path.exists(f"{out}/{obs}_new.json"):
    continue
  for side in ("old", "new"):
    r = load(f"{out}/{obs}_{side}.json")
    t, c = r["timings_s"], r["compile"]
    rows.append(
        f"| {obs} | `{r['tree_commit']}` | {r['wall_s_outside']:.1f} | "
        f"{t['total']:.1f} | {c['backend_compile_s']:.1f} | "
        f"{c['trace_s']:.1f} | {t['local_metric']:.1f} | {t['graph']:.1f} | "
        f"{t['plan2vec']:.1f} | {t['baselines']:.1f} | {t['eval']:.1f} | "
        f"{r['success_rate']:.3f} |")
  old = load(f"{out}/{obs}_old.json")["wall_s_outside"]
  new = load(f"{out}/{obs}_new.json")["wall_s_outside"]
  rows.append(f"| {obs} | new / old | {new / old:.2f} | | | | | | | | | |")
print("\n".join(rows))
