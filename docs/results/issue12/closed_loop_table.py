"""closed-loop-v1 rows from finished runs' closed_loop.json files.

  python docs/results/issue12/closed_loop_table.py DIR/<config>/seed<k> ...

Prints one markdown row per config: mean ± std over the seeds given, the
seeds' values, episodes and commits.
"""

import collections
import json
import os
import sys

import numpy as np


def main(dirs):
  rows = collections.defaultdict(list)
  for d in dirs:
    with open(os.path.join(d, "closed_loop.json")) as f:
      r = json.load(f)
    rows[os.path.basename(os.path.dirname(os.path.normpath(d)))].append(r)
  print("| config | closed-loop success (mean ± std) | per seed | episodes "
        "| mean steps | lookahead | stall breaker | revisit breaker "
        "| controller max_offset | practice episodes "
        "| edges practice dropped | commit |")
  print("|---|---|---|---|---|---|---|---|---|---|---|---|")
  for name, rs in rows.items():
    v = np.array([r["success_rate"] for r in rs])
    print(f"| {name} | {v.mean():.3f} ± {v.std():.3f} | "
          f"{' / '.join(f'{x:.3f}' for x in v)} | {rs[0]['episodes']} | "
          f"{np.mean([r['mean_steps'] for r in rs]):.1f} | "
          f"{rs[0]['agent']['lookahead']} | "
          f"{rs[0]['agent'].get('break_stalls', False)} | "
          f"{rs[0]['agent'].get('break_cycles', False)} | "
          f"{rs[0]['config']['controller']['max_offset']} | "
          f"{rs[0].get('practice_episodes', 0)} | "
          f"{np.mean([r.get('pruned_edges', 0) for r in rs]):.0f} | "
          f"{','.join(sorted({r['commit'][:7] for r in rs}))}"
          f"{' (dirty)' if any(r['dirty'] for r in rs) else ''} |")


if __name__ == "__main__":
  main(sys.argv[1:])
