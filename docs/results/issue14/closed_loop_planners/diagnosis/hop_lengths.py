"""Why lookahead's closed-loop episodes run long: the ground-truth length
of the hops each planner takes on the learned graph, and how far the
agent's waypoint (the 8th hop, `agent.lookahead`) lies from its node.

  python hop_lengths.py RUN_DIR [PAIRS]

RUN_DIR: a c_maze state run (embedding.npy, graph.npz, dataset.npz,
config.json). Ground truth (`pos`) is read for this diagnosis only. Prints
one JSON line per planner.
"""
import json
import sys

import numpy as np

from p2v_jax import graph as graph_lib
from p2v_jax import heads, planners


def main(run_dir, pairs=300):
  with open(f"{run_dir}/config.json") as f:
    config = json.load(f)
  g = np.load(f"{run_dir}/graph.npz")
  graph = graph_lib.from_neighbors(g["idx"], g["score"], g["valid"],
                                   config["graph"]["min_cost"],
                                   config["graph"]["cost_offset"])
  emb = np.load(f"{run_dir}/embedding.npy")
  pos = np.load(f"{run_dir}/dataset.npz")["pos"]
  rng = np.random.default_rng(0)
  starts = rng.integers(0, len(pos), pairs)
  goals = rng.integers(0, len(pos), pairs)
  waypoint = config["agent"]["lookahead"]
  horizon = 100
  for planner in ("greedy", "lookahead", "subgoal"):
    walks = planners.plan_walks(planner, graph, emb, starts, goals,
                                distance=heads.get("l2"), horizon=horizon,
                                lookahead=2)
    moved = walks[:, 1:] != walks[:, :-1]
    hop = np.linalg.norm(pos[walks[:, 1:]] - pos[walks[:, :-1]], axis=-1)
    reached = walks[:, -1] == goals
    hops_taken = moved.sum(1)
    ahead = np.linalg.norm(pos[walks[:, waypoint]] - pos[walks[:, 0]],
                           axis=-1)
    print(json.dumps({
        "planner": planner, "pairs": pairs,
        "reached_within_100_hops": float(reached.mean()),
        "mean_hops_to_goal_when_reached": float(hops_taken[reached].mean()),
        "mean_hop_length": float(hop[moved].mean()),
        "median_hop_length": float(np.median(hop[moved])),
        "mean_waypoint_distance_8_hops": float(ahead.mean()),
        "mean_edge_cost_taken": float(np.mean(np.asarray(graph.cost)[
            walks[:, :-1][moved],
            np.argmax(np.asarray(graph.idx)[walks[:, :-1][moved]] ==
                      walks[:, 1:][moved][:, None], axis=1)]))}))


if __name__ == "__main__":
  main(sys.argv[1], *(int(a) for a in sys.argv[2:]))
