"""Rope and StreetLearn through the whole pipeline on tiny generated data."""

import json

import numpy as np
import pytest

from p2v_jax.data.sources import make_dataset
from experiments.configs import rope as rope_configs
from experiments.configs import streetlearn as sl_configs
from p2v_jax.eval import clean_v1 as evaluation
from p2v_jax import pipeline


def shrink(config):
  # image metric steps are the cost here (~0.1 s each on 2 CPU cores);
  # measured at 100: rope Plan2Vec 1.00 against random 0.34
  config.local_metric.steps = 100
  config.local_metric.steps_per_call = 10
  config.plan2vec.steps = 300
  config.plan2vec.steps_per_call = 50
  config.plan2vec.checkpoint_every = 300
  config.eval.episodes = 100
  config.eval.vae_steps = 20
  config.quiet = True
  return config


@pytest.mark.slow
def test_rope_pipeline_scores_segments(tmp_path):
  config = shrink(rope_configs.get_config("smoke"))
  config.data.n_trajectories, config.data.trajectory_len = 3, 30
  results = pipeline.train_and_evaluate(config, str(tmp_path), make_dataset)
  assert results["domain"] == "rope"
  ds = pipeline.load_dataset(config, str(tmp_path), None)
  # the success radius is the 90th percentile of one poke's mean segment
  # displacement, recomputed here from the saved ground truth
  step = np.linalg.norm(ds.segments[1:] - ds.segments[:-1], axis=-1).mean(-1)
  step = step[ds.traj_id[1:] == ds.traj_id[:-1]]
  assert results["success_radius"] == pytest.approx(np.quantile(step, 0.9))
  assert set(results["baselines"]) == {"sptm_1step", "sptm_full", "vae",
                                       "random", "oracle"}
  # Plan2Vec must beat an untrained Phi on the same graph (measured on this
  # tiny rope: 1.00 against 0.32; 1.00 against 0.34 at 100 metric steps)
  assert results["success_rate"] >= results["baselines"]["random"] + 0.4, (
      results["success_rate"], results["baselines"])
  for name in ("neighbors_per_node.png", "plan_strip.png"):
    assert (tmp_path / "figures" / name).stat().st_size > 1000


@pytest.mark.slow
def test_streetlearn_pipeline_table2_protocol(tmp_path):
  config = shrink(sl_configs.get_config("tiny,smoke"))
  results = pipeline.train_and_evaluate(config, str(tmp_path), make_dataset)
  ds = pipeline.load_dataset(config, str(tmp_path), None)
  spacing = ds.meta["node_spacing"]
  assert results["success_radius"] == pytest.approx(1.05 * spacing)
  # goals lie within 50 steps (here: the whole tiny city) and outside the
  # start's success region
  pairs = evaluation.evaluation_pairs(config.eval, ds, ds.pos,
                                      results["success_radius"])
  gap = np.linalg.norm(ds.pos[pairs[:, 0]] - ds.pos[pairs[:, 1]], axis=1)
  assert np.all(gap >= results["success_radius"])
  assert results["baselines"]["sptm_full"] == 1.0
  saved = json.loads((tmp_path / "results.json").read_text())
  assert saved["domain"] == "streetlearn_tiny"
