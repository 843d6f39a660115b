"""The closed-loop planners table from the copied closed_loop JSONs.

  python docs/results/issue14/closed_loop_planners/table.py

Reads docs/results/issue14/closed_loop_planners/*.json (c_maze state,
seed 0) and */ (one folder per further run: the run's results.json, whose
closed loop is the plan row, and {greedy,subgoal,lookahead}.json); prints
one markdown row per run, success (mean env steps).
"""
import json
import os

HERE = os.path.dirname(os.path.abspath(__file__))
AGENTS = ("plan", "greedy", "subgoal", "lookahead")


def row(name, folder):
  cells = []
  for agent in AGENTS:
    path = os.path.join(folder, f"{agent}.json")
    if agent == "plan" and not os.path.exists(path):
      # the run's own closed loop (plan mode, the default)
      path = os.path.join(folder, "results.json")
    if not os.path.exists(path):
      cells.append("–")
      continue
    with open(path) as f:
      r = json.load(f)
    r = r.get("closed_loop", r)
    want = "plan" if agent == "plan" else "greedy"
    assert r["mode"] == want and (agent == "plan" or r["planner"] == agent), path
    cells.append(f"{r['success_rate']:.3f} ({r['mean_steps']:.1f})")
  return f"| {name} | " + " | ".join(cells) + " |"


def main():
  print("| run | graph plan | greedy on Φ | subgoal on Φ | 2-hop lookahead on Φ |")
  print("|---|---|---|---|---|")
  print(row("c_maze state, seed 0 (mesh_groups=4)", HERE))
  for name in sorted(os.listdir(HERE)):
    folder = os.path.join(HERE, name)
    if os.path.isdir(folder) and name != "diagnosis":
      print(row(name, folder))


if __name__ == "__main__":
  main()
