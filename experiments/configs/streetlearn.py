"""StreetLearn configs (paper §5.3, Table 2): `get_config("<subset>[,smoke]")`.

  --config=experiments/configs/streetlearn.py:small
  --config=experiments/configs/streetlearn.py:medium --config.data.root=DIR

`data.root` is a StreetLearn folder in either layout (p2v_jax.data.
streetlearn); left empty, the generated city stand-in of that size is
written to WORKDIR/city by data_gen.streetlearn and used. The real subsets
tiny / small / medium / large select by the original bounding boxes; the
stand-in is loaded whole (subset "all").

Table 2 protocol: 1-step greedy planning, goals within 50 steps of the start
(steps of the ground-truth street graph, evaluation only), success within
one node spacing of the goal (the goal's panorama or a neighbour of it).
"""

import ml_collections

from experiments.configs import nav

SIZES = ("tiny", "small", "medium", "large")


def get_config(arg: str = "small") -> ml_collections.ConfigDict:
  parts = arg.split(",")
  subset, smoke = parts[0], "smoke" in parts[1:]
  if subset not in SIZES or [p for p in parts[1:] if p != "smoke"]:
    raise ValueError(f"config arg must be '<{'|'.join(SIZES)}>[,smoke]', "
                     f"got {arg!r}")
  c = nav.get_config("c_maze_image" + (",smoke" if smoke else ""))
  c.family = "streetlearn"
  c.layout = f"streetlearn_{subset}"
  c.data = ml_collections.ConfigDict(dict(
      root="", subset=subset, allow_pickle=False, traj_len=10, coverage=4,
      radius_spacings=1.5, seed=-1))
  c.local_metric.max_k = 1
  c.graph.num_neighbors = 64
  c.eval.success_rule = "node_spacing"
  c.eval.success_spacings = 1.05  # the goal's node and its neighbours
  c.eval.max_goal_steps = 50
  c.eval.horizon = 50
  c.eval.heldout = False
  c.eval.true_path_radius = 0.0
  # no simulator to execute plans in (closed-loop-v1 is navigation's)
  c.eval.closed_loop_episodes = 0
  c.eval.baselines = ("sptm_1step", "sptm_full", "vae", "random")
  if smoke:
    c.local_metric.steps = 500
    c.plan2vec.steps = 500
  return c
