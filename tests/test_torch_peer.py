"""p2v_jax.paper.torch_allpairs: the same network in PyTorch (skipped
where torch is not installed: the optional torch-peer extra)."""

import numpy as np
import pytest

from p2v_jax import local_metric as lm
from p2v_jax import nets
from p2v_jax.paper import torch_allpairs

torch = pytest.importorskip("torch")


@pytest.fixture(scope="module")
def metric_and_obs():
  rng = np.random.default_rng(0)
  obs = rng.normal(size=(300, 2)).astype(np.float32)
  net, params = nets.init_network(
      lambda r: nets.StatePairMetric(2, obs.mean(0), obs.std(0), rngs=r), 3)
  return lm.LocalMetric(net), params, obs


def test_same_scores_and_neighbours_as_jax(metric_and_obs):
  metric, params, obs = metric_and_obs
  peer = torch_allpairs.TorchStateMetric(
      torch_allpairs.state_weights(metric, params))
  idx, scores = peer.nearest(obs, 8, chunk_size=64, key_block=100)
  full = np.asarray(metric.scores(params, np.repeat(obs, len(obs), 0),
                                  np.tile(obs, (len(obs), 1)))
                    ).reshape(len(obs), len(obs))
  np.testing.assert_allclose(scores, np.sort(full, 1)[:, :8], atol=1e-5)
  picked = np.take_along_axis(full, idx, 1)
  np.testing.assert_allclose(picked, scores, atol=1e-5)


def test_bench_fields(metric_and_obs):
  metric, params, obs = metric_and_obs
  out = torch_allpairs.bench(metric, params, obs, 8, threads=(1,),
                             key_blocks=(64, 300), chunk_size=64)
  assert len(out["torch_trials"]) == 2 and out["torch_pairs_per_s"] > 0
  assert out["torch_max_score_difference"] < 1e-4
  assert out["torch_best"] in out["torch_trials"]
