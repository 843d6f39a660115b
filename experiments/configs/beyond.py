"""`experiments.beyond` configs: `get_config("[smoke]")`.

  --config=experiments/configs/beyond.py \
      [--config.columns="('streetlearn_medium',)" --config.seeds="(0,)"]
  --config=experiments/configs/beyond.py:smoke

`columns` are names of p2v_jax/paper/beyond.py's COLUMNS; `combinations`
the (head, objective) pairs trained on each column's graph (one factor at
a time from today's l2 + value iteration); every planner scores each.
"""

import ml_collections


def get_config(arg: str = "") -> ml_collections.ConfigDict:
  if arg not in ("", "smoke"):
    raise ValueError(f"config arg must be '' or 'smoke', got {arg!r}")
  smoke = arg == "smoke"
  c = ml_collections.ConfigDict()
  c.columns = (("c_maze_state_smoke",) if smoke else
               ("streetlearn_medium", "image_1000_heldout", "rope",
                "four_rooms_image", "ogbench_giant_stitch",
                "ogbench_teleport"))
  c.combinations = (
      ("l2", "value_iteration"), ("l1", "value_iteration"),
      ("mrn", "value_iteration"), ("iqe", "value_iteration"),
      ("bilinear", "value_iteration"), ("l2", "expectile"),
      ("l2", "distillation"), ("l2", "qrl"))
  c.planners = ("greedy", "lookahead", "astar", "subgoal")
  c.seeds = (0, 1, 2)
  c.overrides = ()  # "dotted.key=value", applied to every run
  # the latent sweep of the best (head, objective, planner)
  c.latents = (2, 3, 8, 16, 64)
  c.latent_seeds = (0,)
  if smoke:
    c.combinations = (("l2", "value_iteration"), ("iqe", "value_iteration"),
                      ("l2", "distillation"))
    c.planners = ("greedy", "astar")
    c.seeds = (0,)
    c.latents = (8,)
    c.overrides = ("plan2vec.steps=200", "eval.episodes=50")
  return c
