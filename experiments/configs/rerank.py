"""Rerank-recall check configs: `get_config("")` (or "full") or "smoke".

  --config=experiments/configs/rerank.py
  --config=experiments/configs/rerank.py --config.pool=2 \
      --config.pipeline.local_metric.conv_channels=16,32 \
      --config.pipeline.data.n_rollouts=300 --config.pipeline.layout=table

`pipeline` is the c_maze image config of experiments/configs/nav.py with
the channel-stacked local metric (any layout: --config.pipeline.layout);
the check trains it,
proposes `num_candidates` pixel-space candidates per node, reranks them
and scores `rows` random nodes against all N exactly.
"""

import ml_collections

from experiments.configs import nav


def get_config(arg: str = "") -> ml_collections.ConfigDict:
  if arg not in ("", "full", "smoke"):
    raise ValueError(f"config arg must be '', 'full' or 'smoke', got "
                     f"{arg!r}")
  smoke = arg == "smoke"
  c = ml_collections.ConfigDict()
  c.rows = 200  # query rows checked exactly
  c.num_candidates = 64  # pixel-space candidates per node
  c.pool = 1  # mean-pool frames by this factor before the candidate search
  c.once_per_pair = False  # score a pair proposed from both ends once
  c.seed = 0  # of the query rows
  p = nav.get_config("c_maze_image")
  p.local_metric.arch = "stacked"
  p.local_metric.steps = 2000
  p.data.n_rollouts = 1000
  # K kept per node, in the candidate graph and in the exact rows
  p.graph.num_neighbors = 32
  p.local_metric.conv_channels = (32, 64)
  if smoke:
    c.rows = 20
    c.num_candidates = 16
    p.data.n_rollouts = 20
    p.local_metric.steps = 20
    p.local_metric.checkpoint_every = 20
    p.graph.num_neighbors = 8
  c.pipeline = p
  return c
