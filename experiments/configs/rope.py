"""Rope config (paper §5.2): `get_config("")` (or "full") or "smoke".

  --config=experiments/configs/rope.py            # generated stand-in
  --config=experiments/configs/rope.py --config.data_path=rope.npz

The data is the MuJoCo rope of data_gen.rope (18 trajectories of 780 pokes)
or any converted rope dataset (experiments.convert_rope). The image
pipeline of the navigation configs, with K = 2 step labels (as the
original's rope metric). Success: the mean distance between corresponding
rope segments of the agent's frame and the goal frame falls below the
90th percentile of that distance between consecutive frames, i.e. "within
about one poke of the goal" (eval.success_rule = "step_quantile").
"""

import ml_collections

from experiments.configs import nav


def get_config(arg: str = "") -> ml_collections.ConfigDict:
  if arg not in ("", "full", "smoke"):
    raise ValueError(f"config arg must be '', 'full' or 'smoke', got "
                     f"{arg!r}")
  smoke = arg == "smoke"
  c = nav.get_config("c_maze_image" + (",smoke" if smoke else ""))
  c.family = "rope"
  c.layout = "rope"
  c.data = ml_collections.ConfigDict(dict(
      n_trajectories=4 if smoke else 18,
      trajectory_len=100 if smoke else 780, seed=-1))
  c.local_metric.max_k = 2
  c.eval.success_rule = "step_quantile"
  c.eval.success_quantile = 0.9
  c.eval.horizon = 100
  c.eval.heldout = False
  c.eval.true_path_radius = 0.0  # no free-space path length for a rope
  # no simulator to execute plans in (closed-loop-v1 is navigation's)
  c.eval.closed_loop_episodes = 0
  c.eval.baselines = ("sptm_1step", "sptm_full", "vae", "random", "oracle")
  c.graph.radius = 1.1  # the paper's rope threshold T = 1.1
  return c
