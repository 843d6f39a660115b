"""Table 1's image cells re-measured (feasibility, closed loop, the
4 800-step VAE) beside the same seeds' cells of the earlier Table 1.

  python docs/results/issue12/image_cells_table.py RUNS_DIR OLD_DIR

RUNS_DIR/<layout>_image/seed<k>/results.json (experiments.table1's runs/);
OLD_DIR/<layout>_seed<k>.json (docs/results/table1/image_runs). Prints one
markdown row per finished run.
"""

import glob
import json
import os
import sys


def main(runs_dir, old_dir):
  print("| layout | seed | clean-v1 | held-out goals | feasible hops "
        "| feasible-only | closed loop | VAE, 4 800 steps | VAE, 1 200 steps "
        "(earlier Table 1) | VAE held-out recon NLL / pixel, 4 800 / 1 200 "
        "| commit | closed loop evaluated at |")
  print("|---|---|---|---|---|---|---|---|---|---|---|---|")
  for path in sorted(glob.glob(os.path.join(runs_dir, "*_image", "seed*",
                                            "results.json"))):
    with open(path) as f:
      r = json.load(f)
    layout = r["domain"]
    old_path = os.path.join(old_dir, f"{layout}_seed{r['seed']}.json")
    with open(old_path) as f:
      old = json.load(f)
    loop = r.get("closed_loop", {}).get("success_rate")
    print(f"| {layout} | {r['seed']} | {r['success_rate']:.3f} | "
          f"{r['heldout_success_rate']:.3f} | "
          f"{r['feasible_hop_fraction']:.3f} | "
          f"{r['feasible_success_rate']:.3f} | "
          f"{'—' if loop is None else f'{loop:.3f}'} | "
          f"{r['baselines']['vae']:.3f} | {old['baselines']['vae']:.3f} | "
          f"{r['vae']['heldout']['recon_loss']:.4f} / "
          f"{old['vae']['heldout']['recon_loss']:.4f} | "
          f"{r['commit'][:7]}{' (dirty)' if r['dirty'] else ''} | "
          f"{_evaluated(r)} |")


def _evaluated(r):
  """The commit of a re-evaluated closed loop (else the run's own)."""
  ev = r.get("closed_loop", {}).get("evaluated")
  if ev is None:
    return "the run"
  return f"{ev['commit'][:7]}{' (dirty)' if ev.get('dirty') else ''}"


if __name__ == "__main__":
  main(*sys.argv[1:])
