"""Table 1 suite configs (paper §5.1): `get_config("")` (or "full") or
"smoke".

  --config=experiments/configs/table1_suite.py
  --config=experiments/configs/table1_suite.py:smoke \
      --config.layouts=open_room --config.obs=state --config.dqn=False \
      --config.sample_rollouts=20 --config.cost_rollouts=30,60

Tuples of strings take a Python literal when they have more than one item
(--config.layouts="('open_room','table')"); of ints, a comma list; an
empty tuple ("()") skips that sweep. The cells' own settings are those of
experiments/configs/nav.py (its smoke variant when `smoke`).
"""

import ml_collections

from experiments.configs import dqn

STALE = ("error", "rerun", "reuse")


def get_config(arg: str = "") -> ml_collections.ConfigDict:
  if arg not in ("", "full", "smoke"):
    raise ValueError(f"config arg must be '', 'full' or 'smoke', got "
                     f"{arg!r}")
  smoke = arg == "smoke"
  c = ml_collections.ConfigDict()
  c.layouts = ("open_room", "table", "c_maze")  # results' "domain"
  c.obs = ("state", "image")
  c.seeds = (0, 1, 2)
  c.smoke = smoke  # cells use nav.py's "<layout>_<obs>,smoke" configs
  c.baselines = ("sptm_1step", "sptm_full", "vae", "random", "oracle")
  # "dotted.key=value" strings applied to every cell's nav.py config (e.g.
  # shorter trainings for a quick check: local_metric.steps=1000)
  c.cell_overrides = ()
  # A finished cell (results.json, DQN json) whose commit or config is not
  # the current one: "error" (stop and say so), "rerun" (delete it and run
  # it again) or "reuse" (keep it knowingly).
  c.stale = "error"
  # DQN with the local metric as reward, on every (layout, obs, seed)
  c.dqn = True
  options = dqn.get_config()
  c.dqn_options = ml_collections.ConfigDict({
      k: options[k] for k in ("reach_threshold", "updates_per_step",
                              "num_envs")})
  # Fig. 6 centre: Plan2Vec (and DQN) on open_room state at these sizes
  c.sample_rollouts = (10, 30, 100, 300, 1000)
  c.sample_seeds = (0, 1)
  # Fig. 6 right: graphs of 10-frame rollouts searched by each edge cost;
  # planning_cost.json holds the first, planning_cost_all.json every one
  c.cost_rollouts = (100, 1000, 10000)  # 1k - 100k nodes
  c.cost_queries = 20
  c.cost_candidates = 64
  c.cost_edges = ("unit", "score")
  if smoke:
    c.seeds = (0,)
    c.sample_rollouts = (10, 100)
    c.sample_seeds = (0,)
    c.cost_rollouts = (100, 300)
    c.cost_queries = 5
  return c
