"""The OGBench columns of the beyond table, per task: for every (head,
objective, planner) the success per seed and per OGBench task (mean over
the seeds run) and the mean episode steps, from the runs' results.json
under runs/ogbench_*/seed<k>/<head>-<objective>/.

  python docs/results/issue14/beyond/ogbench_tasks.py
"""
import json
import os

HERE = os.path.dirname(os.path.abspath(__file__))
COLUMNS = ("ogbench_teleport", "ogbench_giant_stitch")
PLANNERS = ("greedy", "subgoal", "astar")


def main():
  print("| column | head, objective | planner | success per seed | "
        "per task (mean over seeds) | mean steps | commit |")
  print("|---|---|---|---|---|---|---|")
  for column in COLUMNS:
    root = os.path.join(HERE, "runs", column)
    if not os.path.isdir(root):
      continue
    seeds = sorted(s for s in os.listdir(root) if s.startswith("seed"))
    combos = sorted({c for s in seeds for c in os.listdir(os.path.join(
        root, s)) if c != "base"})
    for combo in combos:
      runs = []
      for s in seeds:
        path = os.path.join(root, s, combo, "results.json")
        if os.path.exists(path):
          with open(path) as f:
            runs.append(json.load(f))
      for planner in PLANNERS:
        scores = [r["planners"][planner] for r in runs
                  if planner in r["planners"]]
        if not scores:
          continue
        per_task = [sum(t) / len(scores) for t in zip(
            *(p["per_task"] for p in scores))]
        steps = sum(p["mean_steps"] for p in scores) / len(scores)
        commits = sorted({r["commit"][:7] for r in runs})
        print(f"| {column} | {combo.replace('-', ', ')} | {planner} | "
              + " / ".join(f"{p['success_rate']:.2f}" for p in scores)
              + " | " + " / ".join(f"{t:.2f}" for t in per_task)
              + f" | {steps:.0f} | {', '.join(commits)} |")


if __name__ == "__main__":
  main()
