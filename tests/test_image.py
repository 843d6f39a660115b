"""Image pipeline: conv metrics, candidate search, bad image data, smoke."""

import numpy as np
import pytest

from p2v_jax.data.sources import make_dataset, make_heldout
from experiments.configs import nav
from p2v_jax import local_metric as lm_lib
from p2v_jax import candidates, neighbors, nets, pipeline
from p2v_jax.data.dataset import DataError, TrajectoryDataset


def random_images(n, seed=0):
  return np.random.default_rng(seed).integers(0, 256, (n, 64, 64)).astype(
      np.uint8)


def test_space_to_depth_is_a_lossless_rearrangement():
  x = np.arange(2 * 8 * 8 * 1, dtype=np.float32).reshape(2, 8, 8, 1)
  y = np.asarray(nets.space_to_depth(x, 4))
  assert y.shape == (2, 2, 2, 16)
  np.testing.assert_array_equal(np.sort(y.reshape(-1)), x.reshape(-1))
  # block (0, 1) holds rows 0-3, columns 4-7 of the image
  np.testing.assert_array_equal(np.sort(y[0, 0, 1]),
                                np.sort(x[0, :4, 4:8, 0].reshape(-1)))


def test_siamese_metric_is_a_distance_and_matches_its_encoder():
  net, params = nets.init_network(
      lambda r: nets.SiameseMetric(block=8, channels=(8, 16), rngs=r), 0)
  metric = lm_lib.LocalMetric(net)
  x = random_images(6)
  scores = np.asarray(metric.scores(params, x, x[::-1]))
  z = np.asarray(net.bind(params).encoder(x))
  np.testing.assert_allclose(scores, np.linalg.norm(z - z[::-1], axis=1),
                             rtol=1e-5, atol=1e-5)
  np.testing.assert_allclose(np.asarray(metric.scores(params, x, x)), 0.0)


def test_encoded_metric_scores_features_as_the_metric_scores_frames():
  net, params = nets.init_network(
      lambda r: nets.SiameseMetric(block=8, channels=(8, 16), rngs=r), 0)
  metric = lm_lib.LocalMetric(net)
  x = random_images(6, seed=2)
  z = np.asarray(metric.encode(params, x)[0])
  np.testing.assert_allclose(
      np.asarray(lm_lib.EncodedMetric(metric).scores(params, z, z[::-1])),
      np.asarray(metric.scores(params, x, x[::-1])), rtol=1e-5, atol=1e-5)


def test_stacked_metric_combine_matches_pairwise_calls():
  net, params = nets.init_network(
      lambda r: nets.StackedConvMetric(block=8, channels=(8, 16), rngs=r), 0)
  metric = lm_lib.LocalMetric(net)
  x = random_images(5)
  grid = np.asarray(metric.combine(params, x[:2, None], x[None, :3]))
  for i in range(2):
    for j in range(3):
      direct = float(metric.scores(params, x[i:i + 1], x[j:j + 1])[0])
      assert grid[i, j] == pytest.approx(direct, rel=1e-4, abs=1e-5)


def test_pixel_candidates_against_brute_force():
  x = random_images(70, seed=3)
  cand = neighbors.pixel_candidates(x, 5, chunk_size=32)
  flat = x.reshape(70, -1).astype(np.float64)
  d = ((flat[:, None] - flat[None]) ** 2).sum(-1)
  np.fill_diagonal(d, np.inf)
  expected = np.argsort(d, axis=1)[:, :5]
  for i in range(70):
    assert set(cand[i]) == set(expected[i])


def test_pooled_pixel_candidates_and_once_per_pair_scores():
  x = random_images(40, seed=5)
  pooled = neighbors.pool_images(x, 4)
  assert pooled.shape == (40, 16, 16)
  assert pooled[0, 0, 0] == pytest.approx(x[0, :4, :4].mean())
  cand = neighbors.pixel_candidates(x, 4, chunk_size=16, pool=4)
  flat = pooled.reshape(40, -1).astype(np.float64)
  d = ((flat[:, None] - flat[None]) ** 2).sum(-1)
  np.fill_diagonal(d, np.inf)
  for i in range(40):
    assert set(cand[i]) == set(np.argsort(d[i])[:4])
  net, params = nets.init_network(
      lambda r: nets.StackedConvMetric(block=8, channels=(8, 16), rngs=r), 0)
  metric = lm_lib.LocalMetric(net)
  once = neighbors.score_candidates(metric, params, x, cand,
                                    once_per_pair=True)
  for i in range(40):
    for k, j in enumerate(cand[i]):
      lo, hi = min(i, j), max(i, j)
      direct = float(metric.scores(params, x[lo:lo + 1], x[hi:hi + 1])[0])
      assert once[i, k] == pytest.approx(direct, rel=1e-4, abs=1e-5)


def test_rerank_keeps_forced_and_best_under_radius():
  cand = np.array([[1, 2, 3], [0, 2, 3]], np.int32)
  scores = np.array([[0.9, 0.2, 1.7], [0.5, 1.2, 0.1]], np.float32)
  forced = np.array([[3, -1], [-1, -1]], np.int32)
  out = neighbors.rerank(cand, scores, forced, num_neighbors=3, radius=1.0)
  assert set(out["idx"][0][out["valid"][0]]) == {3, 2, 1}
  # a forced neighbour keeps its own score, even above the radius
  row0 = dict(zip(out["idx"][0].tolist(), out["score"][0].tolist()))
  assert row0[3] == pytest.approx(1.7) and row0[2] == pytest.approx(0.2)
  assert list(out["idx"][1][out["valid"][1]]) == [3, 0]
  assert out["idx"][1][2] == 1 and not out["valid"][1][2]
  # one that was not a candidate gets the radius
  out = neighbors.rerank(cand[:1], scores[:1], np.array([[4, -1]], np.int32),
                         num_neighbors=3, radius=1.0)
  assert out["idx"][0][0] == 4 and out["score"][0][0] == pytest.approx(1.0)


def test_edge_recall_by_hand():
  found = np.array([[1, 2, 0]]), np.array([[True, True, False]])
  exact = np.array([[1, 3, 2]]), np.array([[True, True, True]])
  assert candidates.edge_recall(*found, *exact) == pytest.approx(2 / 3)


@pytest.mark.parametrize("obs,needle", [
    (np.zeros((10, 64, 64), np.float32), "must be uint8"),
    (np.full((10, 64, 64), np.nan, np.float32), "NaN"),
    (np.zeros((10, 64), np.uint8), "must be uint8 [N,H,W]"),
    (np.zeros((0, 64, 64), np.uint8), "empty"),
])
def test_corrupt_image_dataset_one_line_error(tmp_path, obs, needle):
  n = len(obs)
  path = tmp_path / "bad.npz"
  np.savez(path, obs=obs, traj_id=np.zeros(n, np.int32),
           t=np.arange(n, dtype=np.int32))
  with pytest.raises(DataError) as err:
    TrajectoryDataset.load(path)
  message = str(err.value)
  assert str(path) in message and needle in message and "\n" not in message


@pytest.mark.slow
def test_image_smoke_run_learns(tmp_path):
  config = nav.get_config("c_maze_image,smoke")
  config.quiet = True
  config.figures = False
  # shorter than the smoke config (the suite's 10-minute budget; measured:
  # success 1.00, held-out 0.94, metric accuracy 0.979, random 0.09,
  # sptm_1step 0.16; a conv step is ~0.13 s here, so steps are the cost)
  config.local_metric.steps = 250
  config.plan2vec.steps = 600
  config.eval.episodes = 100
  # the baselines the asserts read (the image VAE: tests/test_vae.py)
  config.eval.baselines = ("random", "sptm_1step")
  # a few closed-loop-v1 episodes from rendered frames (the key, not a score)
  config.eval.closed_loop_episodes = 4
  config.eval.closed_loop_steps = 30
  config.controller.steps = 250  # one chunk (steps_per_call 250)
  results = pipeline.train_and_evaluate(config, str(tmp_path), make_dataset,
                                        make_heldout=make_heldout)
  loop = results["closed_loop"]
  assert loop["obs"] == "image" and loop["episodes"] == 4
  assert 0.0 <= loop["success_rate"] <= 1.0
  assert 0 <= loop["mean_steps"] <= 30
  assert results["local_metric"]["accuracy"] >= 0.9
  assert results["success_rate"] >= 0.9
  assert results["success_rate"] >= results["baselines"]["random"] + 0.5
  assert results["success_rate"] >= results["baselines"]["sptm_1step"] + 0.5
  assert results["heldout_success_rate"] >= 0.7


def test_conv_phi_trains_end_to_end_on_frames_without_recompiling():
  """plan2vec.input='pixels': Phi is a conv net of its own over the frames
  (models.build_embedding), embed_all runs it over every frame, and a
  value-iteration chunk trains its conv weights; the second call reuses
  the compile."""
  import jax  # pylint: disable=import-outside-toplevel
  import optax  # pylint: disable=import-outside-toplevel
  from p2v_jax import graph as graph_lib  # pylint: disable=import-outside-toplevel
  from p2v_jax import models, plan2vec  # pylint: disable=import-outside-toplevel
  config = nav.get_config("c_maze_image,smoke")
  config.plan2vec.input = "pixels"
  config.plan2vec.latent = 8
  frames = random_images(12, seed=3)
  inputs = models.phi_inputs(config, None, None, frames)
  assert inputs is frames
  net, params = models.build_embedding(config, inputs, 0)
  assert isinstance(net.bind(params), nets.ConvEncoder)
  emb = np.asarray(plan2vec.embed_all(net, params, frames, chunk_size=5))
  np.testing.assert_allclose(emb, np.asarray(net.bind(params)(frames)),
                             rtol=1e-5, atol=1e-5)
  nodes = np.arange(12)
  valid = np.stack([nodes > 0, nodes < 11], axis=1)
  idx = np.where(valid, np.stack([nodes - 1, nodes + 1], axis=1),
                 nodes[:, None]).astype(np.int32)
  graph = graph_lib.from_neighbors(idx, np.ones((12, 2), np.float32), valid)
  optimizer = optax.adam(1e-3)
  chunk = plan2vec.make_train_chunk(
      net, optimizer, uniform_batch=8, rollout_agents=2, rollout_horizon=4,
      epsilon=0.3, her_fraction=0.5, target_tau=1.0, steps_per_call=2,
      refresh_every=2, seed=0, huber_delta=1.0)
  before = jax.tree_util.tree_map(np.array, params)
  # a copy: the chunk donates its state
  state = plan2vec.init_state(jax.tree_util.tree_map(jax.numpy.array, params),
                              optimizer)
  frames_dev = jax.numpy.asarray(frames)
  state, metrics = chunk(state, frames_dev, graph)
  state, metrics = chunk(state, frames_dev, graph)
  assert np.isfinite(float(metrics["plan2vec/loss"]))
  assert int(state.step) == 4
  assert chunk._cache_size() == 1
  kernel_moved = [
      float(np.max(np.abs(np.asarray(a) - b))) for a, b in zip(
          jax.tree_util.tree_leaves(state.params),
          jax.tree_util.tree_leaves(before)) if b.ndim >= 2]
  # every kernel, both convs' included (the output bias cancels in
  # d = ||Phi(x) - Phi(g)|| and gets no gradient)
  assert len(kernel_moved) == 4 and min(kernel_moved) > 0
  with pytest.raises(ValueError, match="not supported"):
    plan2vec.make_train_chunk(
        net, optimizer, uniform_batch=8, rollout_agents=2, rollout_horizon=4,
        epsilon=0.3, her_fraction=0.5, target_tau=1.0, steps_per_call=4,
        refresh_every=2, seed=0, huber_delta=1.0, mesh_groups=2)(
            state, frames_dev, graph)


def test_conv_phi_refuses_the_closed_loop_before_training(tmp_path):
  config = nav.get_config("c_maze_image,smoke")
  config.plan2vec.input = "pixels"
  config.eval.closed_loop_episodes = 4
  with pytest.raises(ValueError, match="plan2vec.input='pixels'"):
    pipeline.train_and_evaluate(config, str(tmp_path / "run"), make_dataset)
  assert not (tmp_path / "run").exists()
