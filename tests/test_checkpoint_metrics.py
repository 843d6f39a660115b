"""Tests of checkpointing, the metrics log and the resumable loop."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from p2v_jax import local_metric as lm
from p2v_jax import nets
from p2v_jax import training
from p2v_jax.checkpoint import Checkpointer
from p2v_jax.data import pairs as pairs_lib
from p2v_jax.data.dataset import TrajectoryDataset
from p2v_jax.metric_writer import MetricWriter


def trained_metric_state():
  """A local-metric TrainState a few Adam steps in, so every leaf is
  non-trivial."""
  n = 12
  obs = np.linspace(0.0, 1.0, n, dtype=np.float32)[:, None]
  ds = TrajectoryDataset(obs=obs, traj_id=np.repeat([0, 1], 6).astype(
      np.int32), t=np.tile(np.arange(6), 2).astype(np.int32))
  tables = pairs_lib.build_pair_tables(ds, np.array([0, 1]))
  data = lm.PairData.from_tables(ds.obs, tables)
  net, params = nets.init_network(
      lambda rngs: nets.StatePairMetric(
          1, obs.mean(0, keepdims=True), obs.std(0, keepdims=True), embed=8,
          hidden=(8, 8), rngs=rngs), 0)
  metric = lm.LocalMetric(net)
  optimizer = optax.adam(1e-2)
  fresh = lm.init_state(jax.tree_util.tree_map(jnp.copy, params), optimizer)
  chunk = lm.make_train_chunk(metric, optimizer, 16, 3, seed=0)
  state, _ = chunk(lm.init_state(params, optimizer), data)
  return state, fresh


def leaves_with_paths(tree):
  return jax.tree_util.tree_flatten_with_path(tree)[0]


def assert_bit_identical(a, b):
  assert (jax.tree_util.tree_structure(a)
          == jax.tree_util.tree_structure(b))
  for (path, x), (_, y) in zip(leaves_with_paths(a), leaves_with_paths(b)):
    x, y = np.asarray(x), np.asarray(y)
    assert x.dtype == y.dtype and x.shape == y.shape, path
    assert x.tobytes() == y.tobytes(), path


# Checkpointer.


def test_checkpoint_round_trip_is_bit_identical(tmp_path):
  state, fresh = trained_metric_state()
  assert int(state.step) == 3
  expected = jax.device_get(state)
  ckpt = Checkpointer(tmp_path / "ckpt")
  assert ckpt.latest_step() is None
  ckpt.save(3, state)
  ckpt.close()
  # A new Checkpointer (as after a restart) restores against fresh state.
  restored = Checkpointer(tmp_path / "ckpt").restore(3, fresh)
  assert isinstance(restored, training.TrainState)
  assert restored.target_params is None
  assert int(restored.step) == 3
  assert_bit_identical(restored, expected)
  # The Adam moments really were non-trivial (the test could fail).
  mu = jax.tree_util.tree_leaves(restored.opt_state[0].mu)
  assert any(np.any(np.asarray(m) != 0) for m in mu)
  with pytest.raises(AssertionError):
    assert_bit_identical(fresh, expected)


def test_latest_step_and_max_to_keep(tmp_path):
  state = {"x": jnp.arange(3, dtype=jnp.float32), "step": jnp.int32(0)}
  ckpt = Checkpointer(tmp_path, max_to_keep=2)
  for step in (2, 4, 6):
    ckpt.save(step, {"x": state["x"] * step, "step": jnp.int32(step)})
  assert ckpt.latest_step() == 6
  back = ckpt.restore(4, state)
  np.testing.assert_array_equal(back["x"], [0.0, 4.0, 8.0])
  with pytest.raises(FileNotFoundError):
    ckpt.restore(2, state)  # dropped by max_to_keep
  assert Checkpointer(tmp_path).latest_step() == 6


# MetricWriter.


def read_rows(path):
  with open(path) as f:
    return [json.loads(line) for line in f]


def test_writer_writes_rows(tmp_path):
  writer = MetricWriter(tmp_path / "metrics.jsonl")
  row = writer.write("lm", 10, **{"lm/loss": jnp.float32(0.25),
                                  "lm/hist": jnp.arange(3)})
  assert row == {"stage": "lm", "step": 10, "lm/loss": 0.25,
                 "lm/hist": [0, 1, 2]}
  assert read_rows(tmp_path / "metrics.jsonl") == [row]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_writer_refuses_non_finite_loss(tmp_path, bad):
  path = tmp_path / "metrics.jsonl"
  writer = MetricWriter(path)
  writer.write("p2v", 1, **{"plan2vec/loss": 1.0})
  with pytest.raises(FloatingPointError, match="plan2vec/loss"):
    writer.write("p2v", 2, **{"plan2vec/loss": jnp.float32(bad)})
  assert [r["step"] for r in read_rows(path)] == [1]


def test_writer_allows_non_finite_non_loss(tmp_path):
  writer = MetricWriter(tmp_path / "metrics.jsonl")
  row = writer.write("p2v", 1, **{"plan2vec/mean_target": np.nan})
  assert np.isnan(row["plan2vec/mean_target"])


def test_truncate_drops_one_stage_past_a_step(tmp_path):
  path = tmp_path / "metrics.jsonl"
  writer = MetricWriter(path)
  for step in range(1, 6):
    writer.write("a", step, loss=float(step))
    writer.write("b", step, loss=float(-step))
  with open(path, "a") as f:
    f.write('{"stage": "a", "step": 9, "lo')  # a line cut by a kill
  writer.truncate("a", 3)
  rows = read_rows(path)
  assert [(r["stage"], r["step"]) for r in rows] == (
      [("a", 1), ("b", 1), ("a", 2), ("b", 2), ("a", 3), ("b", 3),
       ("b", 4), ("b", 5)])
  assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.jsonl"]


def test_truncate_without_file_is_a_no_op(tmp_path):
  MetricWriter(tmp_path / "none.jsonl").truncate("a", 0)
  assert not (tmp_path / "none.jsonl").exists()


def test_disabled_writer_writes_nothing(tmp_path):
  writer = MetricWriter(tmp_path / "m.jsonl", enabled=False)
  writer.write("a", 1, loss=1.0)
  assert not (tmp_path / "m.jsonl").exists()
  with pytest.raises(FloatingPointError):
    writer.write("a", 2, loss=float("nan"))


# run_resumable.

STEPS_PER_CALL = 2


@jax.jit
def toy_chunk(state):
  """Two steps of a deterministic update that depends on the step counter."""
  x, step = state["x"], state["step"]
  for _ in range(STEPS_PER_CALL):
    x = 0.9 * x + jnp.sin(step.astype(jnp.float32) + jnp.arange(3.0))
    step = step + 1
  return {"x": x, "step": step}, {"toy/loss": jnp.sum(x**2)}


def toy_state():
  return {"x": jnp.zeros(3, jnp.float32), "step": jnp.zeros((), jnp.int32)}


class Killed(Exception):
  pass


def test_resumed_run_matches_uninterrupted(tmp_path):
  total = 12
  reference = training.run_resumable(
      stage="toy", state=toy_state(), chunk_fn=toy_chunk, total_steps=total,
      steps_per_call=STEPS_PER_CALL, checkpointer=None,
      writer=MetricWriter(tmp_path / "ref.jsonl"), checkpoint_every=4,
      quiet=True)
  assert int(reference["step"]) == total

  calls = []

  def dies_on_sixth_call(state):
    calls.append(1)
    if len(calls) == 6:
      raise Killed()
    return toy_chunk(state)

  path = tmp_path / "metrics.jsonl"
  with pytest.raises(Killed):
    training.run_resumable(
        stage="toy", state=toy_state(), chunk_fn=dies_on_sixth_call,
        total_steps=total, steps_per_call=STEPS_PER_CALL,
        checkpointer=Checkpointer(tmp_path / "ckpt"),
        writer=MetricWriter(path), checkpoint_every=4, quiet=True)
  # Killed after logging step 10 but before a checkpoint past step 8.
  assert [r["step"] for r in read_rows(path)] == [2, 4, 6, 8, 10]
  ckpt = Checkpointer(tmp_path / "ckpt")
  assert ckpt.latest_step() == 8

  resumed_calls = []

  def counted(state):
    resumed_calls.append(int(state["step"]))
    return toy_chunk(state)

  final = training.run_resumable(
      stage="toy", state=toy_state(), chunk_fn=counted, total_steps=total,
      steps_per_call=STEPS_PER_CALL, checkpointer=ckpt,
      writer=MetricWriter(path), checkpoint_every=4, quiet=True)
  assert resumed_calls == [8, 10]  # only the lost steps are replayed
  assert_bit_identical(jax.device_get(final), jax.device_get(reference))
  rows = read_rows(path)
  assert [r["step"] for r in rows] == [2, 4, 6, 8, 10, 12]
  assert rows == read_rows(tmp_path / "ref.jsonl")
  assert ckpt.latest_step() == total


def test_init_state_with_and_without_target():
  params = {"w": jnp.arange(3.0)}
  plain = training.init_state(params, optax.adam(1e-3))
  assert plain.target_params is None and int(plain.step) == 0
  # None is an empty subtree: the leaves are params then opt_state
  assert len(jax.tree_util.tree_leaves(plain)) == len(
      jax.tree_util.tree_leaves((params, plain.opt_state, plain.step)))
  target = training.init_state(params, optax.adam(1e-3), with_target=True)
  np.testing.assert_array_equal(target.target_params["w"], params["w"])
  assert target.target_params["w"] is not params["w"]  # a copy


def test_resumes_from_a_checkpoint_without_target_params(tmp_path):
  """Local-metric checkpoints written before TrainState had three fields."""
  state, fresh = trained_metric_state()
  old = {"params": state.params, "opt_state": state.opt_state,
         "step": state.step}
  expected = jax.device_get(old)
  ckpt = Checkpointer(tmp_path / "ckpt")
  ckpt.save(3, old)

  def must_not_run(s):
    raise AssertionError("the checkpoint is at the last step")

  restored = training.run_resumable(
      stage="lm", state=fresh, chunk_fn=must_not_run, total_steps=3,
      steps_per_call=3, checkpointer=ckpt, checkpoint_every=3, quiet=True)
  assert isinstance(restored, training.TrainState)
  assert restored.target_params is None
  assert_bit_identical((restored.params, restored.opt_state, restored.step),
                       (expected["params"], expected["opt_state"],
                        expected["step"]))


def test_run_resumable_with_varying_steps(tmp_path):
  """`steps_done` reads the step from the state (DQN's rounds)."""
  advance = iter([3, 0, 4, 5])

  def chunk(state):
    state = {"step": state["step"] + next(advance)}
    return state, {"toy/loss": float(state["step"])}

  path = tmp_path / "m.jsonl"
  final = training.run_resumable(
      stage="toy", state={"step": 0}, chunk_fn=chunk, total_steps=10,
      steps_done=lambda s: s["step"], writer=MetricWriter(path), quiet=True)
  assert final["step"] == 12  # stops at the first call past the total
  assert [r["step"] for r in read_rows(path)] == [3, 3, 7, 12]
  with pytest.raises(ValueError, match="one of"):
    training.run_resumable(stage="toy", state={}, chunk_fn=chunk,
                           total_steps=4, quiet=True)


def test_run_resumable_without_writer_still_refuses_nan():
  def chunk(state):
    return state + 1, {"toy/loss": float("nan")}

  with pytest.raises(FloatingPointError, match="toy/loss"):
    training.run_resumable(stage="toy", state=0, chunk_fn=chunk,
                           total_steps=2, steps_per_call=1, quiet=True)


def test_run_resumable_rejects_partial_calls(tmp_path):
  with pytest.raises(ValueError, match="multiple"):
    training.run_resumable(
        stage="toy", state=toy_state(), chunk_fn=toy_chunk, total_steps=5,
        steps_per_call=STEPS_PER_CALL, checkpointer=None,
        writer=MetricWriter(tmp_path / "m.jsonl"), checkpoint_every=4,
        quiet=True)
