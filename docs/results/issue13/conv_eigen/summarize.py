"""Table of in_turn.sh's results: wall time, stage times, compile, each
commit's wall time over the first's.

  python summarize.py OUT_DIR OBS COMMIT [COMMIT ...]
"""
import json
import sys

out, obs, commits = sys.argv[1], sys.argv[2], sys.argv[3:]
runs = []
for commit in commits:
  with open(f"{out}/{obs}_{commit}.json") as f:
    runs.append(json.load(f))
print("| obs | commit | wall s (/ first) | XLA compile s | local metric s | "
      "graph s | Plan2Vec s | baselines s (VAE training) | eval s | success "
      "| held-out success |")
print("|" + "---|" * 11)
first = runs[0]["wall_s_outside"]
for r in runs:
  t, c = r["timings_s"], r["compile"]
  vae = r.get("vae", {}).get("train_seconds", float("nan"))
  print(f"| {obs} | `{r['tree_commit']}` | {r['wall_s_outside']:.1f} "
        f"({r['wall_s_outside'] / first:.2f}) | {c['backend_compile_s']:.1f} | "
        f"{t['local_metric']:.1f} | {t['graph']:.1f} | {t['plan2vec']:.1f} | "
        f"{t['baselines']:.1f} ({vae:.1f}) | {t['eval']:.1f} | "
        f"{r['success_rate']:.3f} | {r.get('heldout_success_rate', float('nan')):.3f} |")
print()
print("baselines' success (" + ", ".join(f"`{r['tree_commit']}`" for r in runs)
      + "):")
for name in sorted(runs[0]["baselines"]):
  vals = [r["baselines"].get(name) for r in runs]
  print(f"- {name}: " + " / ".join(
      "–" if v is None else f"{v:.3f}" for v in vals))
