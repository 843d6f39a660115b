"""Tests of the local metric: losses, pair tables, sampling, training."""

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from p2v_jax import local_metric as lm
from p2v_jax import nets
from p2v_jax.data import pairs as pairs_lib
from p2v_jax.data.dataset import TrajectoryDataset


def make_dataset(obs, lengths):
  """Consecutive trajectories 0, 1, ... of the given lengths."""
  traj_id = np.repeat(np.arange(len(lengths)), lengths).astype(np.int32)
  t = np.concatenate([np.arange(n) for n in lengths]).astype(np.int32)
  return TrajectoryDataset(obs=np.asarray(obs, np.float32), traj_id=traj_id,
                           t=t)


def make_metric(obs, seed=0, loss_type="smooth_l1"):
  # [1, D] statistics; [D] ones are covered by
  # test_normalizer_with_vector_statistics_under_strict_ranks.
  mean = obs.mean(0, keepdims=True)
  std = obs.std(0, keepdims=True)
  net, params = nets.init_network(
      lambda rngs: nets.StatePairMetric(
          obs.shape[1], mean, std, embed=32, hidden=(32, 32), rngs=rngs),
      seed)
  return lm.LocalMetric(net, loss_type), params


def chain_dataset(num_traj=6, length=12, step=0.25, seed=0):
  """1-D trajectories walking right along a line from random starts."""
  rng = np.random.default_rng(seed)
  starts = rng.uniform(0.0, 10.0, num_traj)
  x = starts[:, None] + step * np.arange(length)[None]
  return make_dataset(x.reshape(-1, 1), [length] * num_traj)


# Losses.


@pytest.mark.parametrize("score,label,expected", [
    (0.3, 0.0, 0.5 * 0.3**2),
    (0.5, 1.0, 0.5 * 0.5**2),
    (3.0, 0.5, 2.5 - 0.5),
    (-1.0, 2.0, 3.0 - 0.5),
    (1.0, 0.0, 0.5),  # both branches agree at |err| = 1
])
def test_smooth_l1_by_hand(score, label, expected):
  value = lm.smooth_l1_loss(jnp.float32(score), jnp.float32(label))
  assert value.shape == ()
  np.testing.assert_allclose(float(value), expected, rtol=1e-6)


@pytest.mark.parametrize("logit,label,expected", [
    (0.0, 0.5, math.log(2.0)),
    (2.0, 1.0, math.log1p(math.exp(-2.0))),  # near, label 1
    (2.0, 0.0, math.log1p(math.exp(-2.0))),  # near, label 0
    (2.0, 2.0, math.log1p(math.exp(2.0))),  # far
    (-3.0, 2.0, math.log1p(math.exp(-3.0))),  # far
])
def test_nce_by_hand(logit, label, expected):
  value = lm.nce_loss(jnp.float32(logit), jnp.float32(label))
  np.testing.assert_allclose(float(value), expected, rtol=1e-5)


def test_l2_by_hand():
  np.testing.assert_allclose(
      float(lm.l2_loss(jnp.float32(1.5), jnp.float32(0.5))), 0.5)


@pytest.mark.parametrize("fn", [lm.smooth_l1_loss, lm.l2_loss, lm.nce_loss])
def test_losses_reject_batches(fn):
  with pytest.raises(ValueError, match="scalars"):
    fn(jnp.zeros(3), jnp.zeros(3))
  with pytest.raises(ValueError, match="scalars"):
    fn(jnp.float32(0.0), jnp.zeros(1))


def test_unknown_loss_type():
  metric, _ = make_metric(np.arange(4, dtype=np.float32)[:, None])
  with pytest.raises(ValueError, match="loss_type"):
    lm.LocalMetric(metric.net, "hinge")


def test_nce_scores_on_label_scale():
  obs = np.random.default_rng(0).normal(size=(8, 2)).astype(np.float32)
  metric, params = make_metric(obs, loss_type="nce")
  raw = metric.raw(params, obs, obs[::-1])
  scores = metric.scores(params, obs, obs[::-1])
  np.testing.assert_allclose(scores, 2.0 / (1.0 + np.exp(raw)), rtol=1e-5)


# Pair tables.


def hand_dataset():
  # Trajectory 0: frames 0 and 1 are identical (pushed into a wall).
  return make_dataset([[0.0], [0.0], [1.0], [2.0], [5.0], [6.0]], [4, 2])


def table_set(tables):
  return {(int(a), int(b), float(c)) for a, b, c in zip(
      tables.pos_first, tables.pos_second, tables.pos_label)}


def test_pair_tables_one_step():
  tables = pairs_lib.build_pair_tables(hand_dataset(), np.array([0, 1]))
  assert tables.identical_tol == pytest.approx(0.1)  # 0.1 * median step 1
  assert len(tables.pos_first) == 8  # no duplicates
  assert table_set(tables) == {
      (0, 1, 0.0), (1, 0, 0.0), (1, 2, 1.0), (2, 1, 1.0), (2, 3, 1.0),
      (3, 2, 1.0), (4, 5, 1.0), (5, 4, 1.0)}
  np.testing.assert_array_equal(tables.nodes, np.arange(6))
  assert tables.pos_first.dtype == np.int32
  assert tables.pos_label.dtype == np.float32


def test_pair_tables_two_steps():
  tables = pairs_lib.build_pair_tables(hand_dataset(), np.array([0, 1]),
                                       max_k=2)
  assert table_set(tables) == {
      (0, 1, 0.0), (1, 0, 0.0), (1, 2, 0.5), (2, 1, 0.5), (2, 3, 0.5),
      (3, 2, 0.5), (4, 5, 0.5), (5, 4, 0.5),
      (0, 2, 1.0), (2, 0, 1.0), (1, 3, 1.0), (3, 1, 1.0)}
  assert tables.max_k == 2


def test_pair_tables_restricted_to_split():
  tables = pairs_lib.build_pair_tables(hand_dataset(), np.array([1]))
  assert table_set(tables) == {(4, 5, 1.0), (5, 4, 1.0)}
  np.testing.assert_array_equal(tables.nodes, [4, 5])


# Regression: obs_distance once reshaped with -1, which numpy rejects for 0
# rows, so build_pair_tables crashed when some k in 1..K had no pair.
def test_pair_tables_k_longer_than_split_trajectories():
  # Trajectory 1 has 2 frames: it has 1-step pairs but no 2-step pair.
  tables = pairs_lib.build_pair_tables(hand_dataset(), np.array([1]),
                                       max_k=2)
  assert table_set(tables) == {(4, 5, 0.5), (5, 4, 0.5)}


@pytest.mark.parametrize("max_k", [1, 2])
def test_pair_tables_by_row_ranges_equal_the_direct_ones(max_k):
  # map_rows computes the identical-frame check over row ranges (a
  # multi-process run: each process its own rows); here in three ranges
  def three_ranges(fn, m):
    cuts = [0, m // 3, 2 * m // 3, m]
    return np.concatenate([fn(a, b) for a, b in itertools.pairwise(cuts)])

  ds = hand_dataset()
  for split in (np.array([0, 1]), np.array([1])):
    direct = pairs_lib.build_pair_tables(ds, split, max_k=max_k)
    ranged = pairs_lib.build_pair_tables(ds, split, max_k=max_k,
                                         map_rows=three_ranges)
    assert table_set(ranged) == table_set(direct)
    np.testing.assert_array_equal(ranged.pos_label, direct.pos_label)


def test_identical_steps_reads_blocks_of_rows():
  obs = np.array([[0.0], [0.0], [1.0], [1.0], [1.0], [3.0]], np.float32)
  expect = [True, False, True, True, False]
  for block in (1, 2, 5):
    got = pairs_lib.identical_steps(obs, 1, 0.1, 0, 5, block=block)
    assert got.tolist() == expect
  assert pairs_lib.identical_steps(obs, 1, 0.1, 2, 4).tolist() == [True, True]
  assert pairs_lib.identical_steps(obs, 1, 0.1, 3, 3).shape == (0,)


def test_pair_tables_need_a_step():
  ds = make_dataset([[0.0], [1.0]], [1, 1])
  with pytest.raises(ValueError, match="single frame"):
    pairs_lib.build_pair_tables(ds, np.array([0, 1]))


# Pair sampling.


def test_sample_pairs_labels():
  rng = np.random.default_rng(1)
  lengths = [5, 4, 6, 1]
  obs = rng.normal(size=(sum(lengths), 3)).astype(np.float32)
  obs[1] = obs[0]  # identical consecutive frames in trajectory 0
  obs[7] = obs[6]  # and in trajectory 1
  ds = make_dataset(obs, lengths)
  max_k = 3
  split = np.array([0, 1, 2])
  tables = pairs_lib.build_pair_tables(ds, split, max_k=max_k,
                                       identical_tol=1e-6)
  data = lm.PairData.from_tables(ds.obs, tables)
  sample = jax.jit(lambda key: lm.sample_pairs(key, data, 128))
  table = table_set(tables)
  in_split = set(tables.nodes.tolist())
  seen_rand_labels = set()
  for seed in range(4):
    first, second, label = map(np.asarray, sample(jax.random.key(seed)))
    assert first.shape == second.shape == label.shape == (128,)
    assert label.dtype == np.float32
    assert set(first.tolist()) <= in_split
    assert set(second.tolist()) <= in_split
    # 1 : 2 : 1 identity : k-step : random.
    np.testing.assert_array_equal(first[:32], second[:32])
    np.testing.assert_array_equal(label[:32], 0.0)
    for a, b, c in zip(first[32:96], second[32:96], label[32:96]):
      assert (int(a), int(b), float(c)) in table
    a, b, got = first[96:], second[96:], label[96:]
    dt = np.abs(ds.t[a] - ds.t[b])
    close = (ds.traj_id[a] == ds.traj_id[b]) & (dt <= max_k)
    same_obs = np.all(ds.obs[a] == ds.obs[b], axis=1)
    expected = np.where(close, np.where(same_obs, 0.0, dt / max_k), 2.0)
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    seen_rand_labels |= set(np.round(got, 4).tolist())
  # The random part exercised the near branch as well as the far one.
  assert 2.0 in seen_rand_labels
  assert seen_rand_labels & {0.3333, 0.6667, 1.0}


# Accuracy by class.


@pytest.mark.parametrize("loss_type", ["smooth_l1", "infonce"])
def test_scores_from_features_equal_the_scores_of_the_frames(loss_type):
  # what a process holding only its rows of frames scores held-out pairs
  # with: the gathered features, combined
  from p2v_jax import neighbors  # pylint: disable=import-outside-toplevel
  obs = np.random.default_rng(2).normal(size=(300, 3)).astype(np.float32)
  metric, params = make_metric(obs, seed=1, loss_type=loss_type)
  rng = np.random.default_rng(3)
  first, second = rng.integers(0, 300, 250), rng.integers(0, 300, 250)
  direct = lm.score_pairs(metric, params, obs, first, second, batch_size=64)
  encoded = lm.score_encoded_pairs(
      metric, params, neighbors.encode_all(metric, params, obs), first,
      second, batch_size=64)
  assert encoded.shape == (250,) and encoded.dtype == np.float32
  np.testing.assert_allclose(encoded, direct, rtol=1e-6, atol=1e-6)
  assert lm.score_encoded_pairs(metric, params, neighbors.encode_all(
      metric, params, obs), first[:0], second[:0]).shape == (0,)


def test_accuracy_by_class_by_hand():
  # K = 2: levels 0, 0.5, 1, 2.
  scores = np.array([0.1, 0.3,  # same: -> 0 (ok), -> 0.5 (wrong)
                     0.6, 0.9, 1.6,  # near: 0.5 ok, 1 ok, 2 wrong
                     1.9, 1.4,  # far: 2 ok, 1 wrong
                     0.05, 0.7])  # identical-step: 0 ok, 0.5 wrong
  code = np.array([0, 0, 1, 1, 1, 2, 2, 3, 3])
  label = np.array([0, 0, 0.5, 1, 0.5, 2, 2, 0, 0], np.float32)
  acc = lm.accuracy_by_class(scores, label, code, max_k=2)
  assert acc["same"] == pytest.approx(0.5)
  assert acc["near"] == pytest.approx(2 / 3)
  assert acc["far"] == pytest.approx(0.5)
  assert acc["identical_step"] == pytest.approx(0.5)
  assert acc["accuracy"] == pytest.approx((0.5 + 2 / 3 + 0.5) / 3)


def test_accuracy_by_class_skips_absent_classes():
  acc = lm.accuracy_by_class(np.array([0.9, 1.2]), np.array([1.0, 2.0]),
                             np.array([1, 2]), max_k=1)
  assert "same" not in acc and "identical_step" not in acc
  assert acc["near"] == 1.0 and acc["far"] == 0.0
  assert acc["accuracy"] == pytest.approx(0.5)


# Training.


def fixed_batch_loss(metric, params, data, key):
  first, second, label = lm.sample_pairs(key, data, 1024)
  raw = metric.raw(params, data.obs[first], data.obs[second])
  return float(jnp.mean(jax.vmap(metric.example_loss)(raw, label)))


def test_training_reduces_loss_without_recompiling(compile_log):
  ds = chain_dataset()
  tables = pairs_lib.build_pair_tables(ds, np.unique(ds.traj_id))
  data = lm.PairData.from_tables(ds.obs, tables)
  metric, params = make_metric(ds.obs)
  key = jax.random.key(99)
  before = fixed_batch_loss(metric, params, data, key)
  optimizer = optax.adam(3e-3)
  state = lm.init_state(params, optimizer)
  chunk = lm.make_train_chunk(metric, optimizer, batch_size=64,
                              steps_per_call=50, seed=0)
  with compile_log() as first_call:
    state, metrics = chunk(state, data)
  assert "jit(chunk)" in first_call
  with compile_log() as second_call:
    state, metrics = chunk(state, data)
  assert second_call == []
  for _ in range(4):
    state, metrics = chunk(state, data)
  if hasattr(chunk, "_cache_size"):
    assert chunk._cache_size() == 1
  assert int(state.step) == 300
  assert np.isfinite(float(metrics["local_metric/loss"]))
  after = fixed_batch_loss(metric, state.params, data, key)
  assert after < before / 5, (before, after)


def test_train_chunk_is_deterministic_and_grouping_free():
  ds = chain_dataset(num_traj=3, length=6)
  tables = pairs_lib.build_pair_tables(ds, np.unique(ds.traj_id))
  data = lm.PairData.from_tables(ds.obs, tables)
  metric, params = make_metric(ds.obs)
  optimizer = optax.sgd(1e-2)
  copy = lambda tree: jax.tree_util.tree_map(jnp.copy, tree)
  one = lm.make_train_chunk(metric, optimizer, 16, 4, seed=5)
  two = lm.make_train_chunk(metric, optimizer, 16, 2, seed=5)
  a = one(lm.init_state(copy(params), optimizer), data)[0]
  b = lm.init_state(copy(params), optimizer)
  b = two(b, data)[0]
  b = two(b, data)[0]
  assert int(a.step) == int(b.step) == 4
  for x, y in zip(jax.tree_util.tree_leaves(a.params),
                  jax.tree_util.tree_leaves(b.params)):
    np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5,
                               atol=1e-6)


def test_normalizer_with_vector_statistics_under_strict_ranks():
  # Regression: `x - mean` with x [B, D] and mean [D] used to be an implicit
  # rank promotion, an error under jax_numpy_rank_promotion='raise'.
  rng = np.random.default_rng(0)
  obs = rng.normal(size=(6, 2)).astype(np.float32)
  mean, std = obs.mean(0), obs.std(0)
  norm = nets.Normalizer(mean, std)
  np.testing.assert_allclose(norm(jnp.asarray(obs)), (obs - mean) / std,
                             rtol=1e-5, atol=1e-6)
  batch = rng.normal(size=(3, 4, 2)).astype(np.float32)
  np.testing.assert_allclose(norm(jnp.asarray(batch)), (batch - mean) / std,
                             rtol=1e-5, atol=1e-6)
  outs = []
  for m, s in ((mean, std), (mean[None], std[None])):
    net, params = nets.init_network(
        lambda rngs, m=m, s=s: nets.StatePairMetric(
            2, m, s, embed=8, hidden=(8, 8), rngs=rngs), 0)
    outs.append(net.bind(params)(jnp.asarray(obs), jnp.asarray(obs[::-1])))
  assert outs[0].shape == (6,)
  np.testing.assert_allclose(outs[0], outs[1], rtol=1e-5, atol=1e-6)


def test_infonce_by_hand():
  logits = jnp.array([2.0, 0.0, 0.0])
  np.testing.assert_allclose(float(lm.infonce_loss(logits)),
                             np.log(np.exp(2.0) + 2.0) - 2.0, rtol=1e-6)
  with pytest.raises(ValueError, match="logits"):
    lm.infonce_loss(jnp.zeros((2, 2)))


def test_batch_infonce_against_every_pair_scored_in_full():
  """The encode / combine matrix equals scoring all M^2 pairs one by one."""
  ds = chain_dataset()
  metric, params = make_metric(ds.obs, loss_type="infonce")
  rng = np.random.default_rng(0)
  batch = 16  # its middle half, 8 pairs, are the k-step positives
  a = jnp.asarray(ds.obs[rng.integers(0, len(ds.obs), batch)])
  b = jnp.asarray(ds.obs[rng.integers(0, len(ds.obs), batch)])
  got = float(lm.batch_infonce_loss(metric, params, a, b, batch))
  anchors, positives = a[4:12], b[4:12]
  energy = np.array([[float(metric.raw(params, anchors[i:i + 1],
                                       positives[j:j + 1])[0])
                      for j in range(8)] for i in range(8)])
  logits = -energy
  want = np.mean([np.log(np.exp(logits[i]).sum()) - logits[i, i]
                  for i in range(8)])
  np.testing.assert_allclose(got, want, rtol=1e-5)


def test_infonce_training_ranks_near_pairs_first():
  ds = chain_dataset()
  tables = pairs_lib.build_pair_tables(ds, np.unique(ds.traj_id))
  data = lm.PairData.from_tables(ds.obs, tables)
  metric, params = make_metric(ds.obs, loss_type="infonce")
  optimizer = optax.adam(3e-3)
  chunk = lm.make_train_chunk(metric, optimizer, batch_size=64,
                              steps_per_call=100, seed=0)
  state = lm.init_state(params, optimizer)
  for _ in range(3):
    state, metrics = chunk(state, data)
  assert np.isfinite(float(metrics["local_metric/loss"]))
  first, second, label = lm.sample_pairs(jax.random.key(7), data, 256)
  scores = np.asarray(metric.scores(state.params, data.obs[first],
                                    data.obs[second]))
  label = np.asarray(label)
  near = scores[(label > 0) & (label < 2)]
  far = scores[label == 2]
  assert near.mean() < far.mean() and ((0 <= scores) & (scores <= 2)).all()
  with pytest.raises(ValueError, match="per-pair"):
    metric.example_loss(jnp.array(0.0), jnp.array(1.0))
