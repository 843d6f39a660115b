"""The contrastive local metric f(x, x') (paper §4.1, Alg. 1).

Per-example losses, batched with `vmap` at the call site; a jitted chunk of
train steps (`lax.scan` inside, state donated); held-out accuracy per class.
A smaller score means closer: ~0 same frame, ~k/K k steps apart, ~2 far.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import nnx, struct

from p2v_jax import mesh as mesh_lib
from p2v_jax import training
from p2v_jax import xla_options
from p2v_jax.data import pairs as pairs_lib
from p2v_jax.nets import Network

LOSS_TYPES = ("smooth_l1", "l2", "nce", "infonce")


def smooth_l1_loss(score: jax.Array, label: jax.Array) -> jax.Array:
  """Regression loss for one pair; score and label are scalars."""
  if score.ndim != 0 or label.ndim != 0:
    raise ValueError(f"expected scalars, got {score.shape}, {label.shape}")
  err = jnp.abs(score - label)
  return jnp.where(err < 1.0, 0.5 * err**2, err - 0.5)


def l2_loss(score: jax.Array, label: jax.Array) -> jax.Array:
  if score.ndim != 0 or label.ndim != 0:
    raise ValueError(f"expected scalars, got {score.shape}, {label.shape}")
  return 0.5 * (score - label) ** 2


def nce_loss(logit: jax.Array, label: jax.Array) -> jax.Array:
  """Binary NCE for one pair: near (label < 2) against negatives (label 2)."""
  if logit.ndim != 0 or label.ndim != 0:
    raise ValueError(f"expected scalars, got {logit.shape}, {label.shape}")
  near = (label < pairs_lib.FAR_LABEL - 0.5).astype(logit.dtype)
  return optax.sigmoid_binary_cross_entropy(logit, near)


def infonce_loss(logits: jax.Array) -> jax.Array:
  """The paper's Eq. (1) with in-batch negatives, for one anchor: logits
  [M] (-energy) of the anchor against the M positives of the batch, its
  own first (row i of the [M, M] matrix rolled so the diagonal leads):
  -log exp(l_0) / sum_j exp(l_j)."""
  if logits.ndim != 1:
    raise ValueError(f"expected logits [M], got {logits.shape}")
  return jax.nn.logsumexp(logits) - logits[0]


@dataclasses.dataclass(frozen=True)
class LocalMetric:
  """A local-metric network plus its loss type; all methods are pure.

  For `nce` the network outputs a logit of "near" and the score is
  2 * sigmoid(-logit), so scores live on the same 0..2 scale in all modes.
  For `infonce` the network outputs an energy e (f(x, c) = exp(-e) in the
  paper's Eq. (1)) and the score is 2 * sigmoid(e); it trains on the
  batch's k-step pairs only, each anchor's positive against the other
  anchors' positives. Its energies carry no absolute level, so its scores
  rank pairs but do not say "one step": build its graph by rank
  (`graph.radius` 2, the `num_neighbors` best) rather than by a radius.
  """

  net: Network
  loss_type: str = "smooth_l1"

  def __post_init__(self):
    if self.loss_type not in LOSS_TYPES:
      raise ValueError(f"loss_type must be one of {LOSS_TYPES}, got "
                       f"{self.loss_type!r}")

  def _to_score(self, raw: jax.Array) -> jax.Array:
    if self.loss_type == "infonce":
      return 2.0 * jax.nn.sigmoid(raw)
    if self.loss_type == "nce":
      return 2.0 * jax.nn.sigmoid(-raw)
    return raw

  def raw(self, params, obs_a: jax.Array, obs_b: jax.Array) -> jax.Array:
    return self.net.bind(params)(obs_a, obs_b)

  def scores(self, params, obs_a: jax.Array, obs_b: jax.Array) -> jax.Array:
    """[B, ...] x [B, ...] -> [B] scores."""
    return self._to_score(self.raw(params, obs_a, obs_b))

  def encode(self, params, obs: jax.Array) -> Any:
    """Per-point features, computed once per node for all-pairs scoring."""
    return self.net.bind(params).encode(obs)

  def combine(self, params, query: Any, key: Any) -> jax.Array:
    """Scores of encoded queries against encoded keys (broadcasting)."""
    return self._to_score(self.net.bind(params).combine(query, key))

  def pair_flops(self, params) -> int:
    return self.net.bind(params).pair_flops()

  def example_loss(self, raw: jax.Array, label: jax.Array) -> jax.Array:
    if self.loss_type == "infonce":
      raise ValueError("infonce has no per-pair loss (batch_infonce_loss)")
    fn = dict(smooth_l1=smooth_l1_loss, l2=l2_loss, nce=nce_loss)
    return fn[self.loss_type](raw, label)


@dataclasses.dataclass(frozen=True)
class EncodedMetric:
  """A siamese LocalMetric's scores on inputs it has already encoded.

  `scores(params, z_a, z_b)` = the metric's score of the two observations
  whose `encode` features are z_a, z_b [B, F]: what lets a consumer that
  only holds features (the closed-loop agent on images, whose observations
  are the conv features Phi reads) query the metric without re-encoding
  frames. Only a metric whose query and key features are the same (the
  siamese one) can be viewed this way.
  """

  metric: LocalMetric

  def scores(self, params, z_a: jax.Array, z_b: jax.Array) -> jax.Array:
    """[B, F] x [B, F] -> [B] scores."""
    return self.metric.combine(params, z_a, z_b)


@struct.dataclass
class PairData:
  """Device copies of the observations and pair tables of one split."""

  obs: jax.Array
  nodes: jax.Array
  pos_first: jax.Array
  pos_second: jax.Array
  pos_label: jax.Array
  traj_id: jax.Array
  t: jax.Array
  max_k: int = struct.field(pytree_node=False)
  identical_tol: float = struct.field(pytree_node=False)

  @classmethod
  def from_tables(cls, obs: np.ndarray, tables: pairs_lib.PairTables,
                  mesh=None) -> PairData:
    """With a `mesh` (p2v_jax/mesh.py) the observations, by far the largest
    leaf, are split over its devices by rows (`mesh_lib.split_rows`: each
    device holds N / D frames and each process places only its own) and
    the pair tables are replicated; the batches gathered from them are the
    same values either way."""
    table_leaves = dict(nodes=tables.nodes, pos_first=tables.pos_first,
                        pos_second=tables.pos_second,
                        pos_label=tables.pos_label, traj_id=tables.traj_id,
                        t=tables.t)
    if mesh is None:
      table_leaves = {k: jnp.asarray(v) for k, v in table_leaves.items()}
    else:
      table_leaves = mesh_lib.replicate(table_leaves, mesh)
    return cls(obs=mesh_lib.split_rows(obs, mesh), **table_leaves,
               max_k=tables.max_k, identical_tol=tables.identical_tol)


def _obs_distance(obs_a: jax.Array, obs_b: jax.Array) -> jax.Array:
  a = obs_a.reshape(obs_a.shape[0], -1).astype(jnp.float32)
  b = obs_b.reshape(obs_b.shape[0], -1).astype(jnp.float32)
  if obs_a.dtype == jnp.uint8:
    return jnp.abs(a - b).mean(-1)
  return jnp.sqrt(jnp.sum((a - b) ** 2, -1))


def sample_pairs(key: jax.Array, data: PairData,
                 batch_size: int) -> tuple[jax.Array, jax.Array, jax.Array]:
  """A batch of labelled pairs, 1 : 2 : 1 identity : k-step : random.

  Returns:
    first, second: int32 [B] frame indices; label: float32 [B].
  """
  n_same = batch_size // 4
  n_near = batch_size // 2
  n_rand = batch_size - n_same - n_near
  k_same, k_near, k_a, k_b = jax.random.split(key, 4)
  same = jax.random.choice(k_same, data.nodes, (n_same,))
  near = jax.random.randint(k_near, (n_near,), 0, data.pos_first.shape[0])
  rand_a = jax.random.choice(k_a, data.nodes, (n_rand,))
  rand_b = jax.random.choice(k_b, data.nodes, (n_rand,))
  dt = jnp.abs(data.t[rand_a] - data.t[rand_b])
  close = (data.traj_id[rand_a] == data.traj_id[rand_b]) & (dt <= data.max_k)
  ident = _obs_distance(data.obs[rand_a], data.obs[rand_b]) <= (
      data.identical_tol)
  rand_label = jnp.where(close, jnp.where(ident, 0.0, dt / data.max_k),
                         pairs_lib.FAR_LABEL)
  first = jnp.concatenate([same, data.pos_first[near], rand_a])
  second = jnp.concatenate([same, data.pos_second[near], rand_b])
  label = jnp.concatenate([jnp.zeros(n_same), data.pos_label[near],
                           rand_label]).astype(jnp.float32)
  return first, second, label


def init_state(params: nnx.State, optimizer: optax.GradientTransformation
               ) -> training.TrainState:
  """The local metric's state at step 0 (no target network)."""
  return training.init_state(params, optimizer)


def batch_infonce_loss(metric: LocalMetric, params, obs_a: jax.Array,
                       obs_b: jax.Array, batch_size: int) -> jax.Array:
  """Eq. (1) over the k-step pairs of a `sample_pairs` batch (its middle
  half): every anchor against every positive of the batch through the
  metric's encode / combine, [M, M] logits (-energy), the diagonal the
  target. The stacked image metric scores the M^2 pairs in full."""
  lo = batch_size // 4
  hi = lo + batch_size // 2
  model = metric.net.bind(params)
  query = model.encode(obs_a[lo:hi])
  key = model.encode(obs_b[lo:hi])
  # encode gives (query part, key part); energies of every anchor i
  # against every positive j, logits = -energy
  logits = -model.combine(query[0][:, None], key[1][None])
  m = logits.shape[0]
  rolled = jax.vmap(jnp.roll)(logits, -jnp.arange(m))  # own positive first
  return jnp.mean(jax.vmap(infonce_loss)(rolled))


def _summarize(losses: jax.Array) -> dict[str, jax.Array]:
  """[steps] losses -> the chunk's logged mean."""
  return {"local_metric/loss": jnp.mean(losses)}


def make_train_chunk(metric: LocalMetric,
                     optimizer: optax.GradientTransformation,
                     batch_size: int, steps_per_call: int, seed: int,
                     stepwise: bool = False, mesh=None, mesh_groups: int = 0):
  """Returns jitted `chunk(state, data) -> (state, metrics)` (state donated).

  With a `mesh` (p2v_jax/mesh.py; state replicated on it, data from
  `PairData.from_tables(..., mesh)`: frames split by rows) each
  step's batch of pairs is split over its devices and the compiler
  averages the gradients; `batch_size` must divide by the device count.
  With `mesh_groups` > 0 the gradient is the mean over that many fixed
  slices of the batch instead (`mesh_lib.grouped_value_and_grad`): the
  same bits on every mesh whose size divides it, at some speed.

  Each step draws its batch from `fold_in(key(seed), step)`, so results do
  not depend on how steps are grouped into calls or on restarts.
  `stepwise=True` (conv metrics) runs one jitted step at a time instead of a
  scan (`training.StepwiseChunk`): XLA's CPU backend runs convolutions
  inside a while loop about 30x slower than outside one (measured: 550 vs
  17 ms per siamese conv step), and one step compiles in a fraction of an
  unrolled chunk's time (2.6 s against 9.2 s for 10 image steps) and gives
  the same bits on every mesh size under `mesh_groups`.
  """
  base_key = jax.random.key(seed)
  if mesh_groups and metric.loss_type == "infonce":
    raise ValueError("mesh_groups: InfoNCE's negatives are the whole batch, "
                     "it cannot be split into groups")

  def loss_fn(params, obs_a, obs_b, label):
    if metric.loss_type == "infonce":
      return batch_infonce_loss(metric, params, obs_a, obs_b, batch_size)
    raw = metric.raw(params, obs_a, obs_b)
    return jnp.mean(jax.vmap(metric.example_loss)(raw, label))

  def grouped_loss_fn(params, obs_a, obs_b, label):
    return loss_fn(params, obs_a, obs_b, label), label

  apply_update = training.update_fn(optimizer, fenced=bool(mesh_groups))

  def one_step(state: training.TrainState, data: PairData):
    key = jax.random.fold_in(base_key, state.step)
    first, second, label = sample_pairs(key, data, batch_size)
    if mesh_groups:
      (loss, _), grads = mesh_lib.grouped_value_and_grad(
          grouped_loss_fn, mesh_groups, mesh)(
              state.params, data.obs[first], data.obs[second], label)
    else:
      obs_a, obs_b, label = mesh_lib.shard_rows(
          (data.obs[first], data.obs[second], label), mesh)
      loss, grads = jax.value_and_grad(loss_fn)(state.params, obs_a, obs_b,
                                                label)
    params, opt_state = apply_update(grads, state.opt_state, state.params)
    state = state.replace(params=params, opt_state=opt_state,
                          step=state.step + 1)
    return state, loss

  if stepwise:
    return training.StepwiseChunk(one_step, steps_per_call, _summarize)

  def chunk(state: training.TrainState, data: PairData):
    state, losses = jax.lax.scan(lambda s, _: one_step(s, data), state,
                                 None, length=steps_per_call)
    return state, _summarize(losses)

  return jax.jit(chunk, donate_argnums=0,
                 compiler_options=xla_options.conv_compiler_options())


@functools.partial(jax.jit, static_argnames=("metric",))
def batch_scores(metric: LocalMetric, params, obs_a: jax.Array,
                 obs_b: jax.Array) -> jax.Array:
  """Jitted `metric.scores`: [B, ...] x [B, ...] -> float32 [B].

  One compile per (metric, batch shape); `metric` is static (hashed by its
  network's identity and its loss type).
  """
  return metric.scores(params, obs_a, obs_b)


def score_pairs(metric: LocalMetric, params, obs: np.ndarray,
                first: np.ndarray, second: np.ndarray,
                batch_size: int = 4096) -> np.ndarray:
  """Scores of explicit pairs, in fixed-size padded batches: float32 [M].

  Every batch has `batch_size` rows, so any number of pairs reuses one
  compile of `batch_scores`.
  """
  out = []
  for lo in range(0, len(first), batch_size):
    i, j = first[lo:lo + batch_size], second[lo:lo + batch_size]
    pad = batch_size - len(i)
    i = np.pad(i, (0, pad))
    j = np.pad(j, (0, pad))
    scores = batch_scores(metric, params, obs[i], obs[j])
    out.append(np.asarray(scores)[:batch_size - pad])
  return np.concatenate(out) if out else np.zeros((0,), np.float32)


def score_encoded_pairs(metric: LocalMetric, params, features: Any,
                        first: np.ndarray, second: np.ndarray,
                        batch_size: int = 4096) -> np.ndarray:
  """`score_pairs` from features every node already has (`encode_all`'s
  (query, key) leaves [N, ...]): the query half of `first`, the key half
  of `second`, combined in padded batches; float32 [M]. What a process that
  holds only its own rows of frames scores held-out pairs with."""
  query, key = features
  out = []
  for lo in range(0, len(first), batch_size):
    i, j = first[lo:lo + batch_size], second[lo:lo + batch_size]
    pad = batch_size - len(i)
    i, j = np.pad(i, (0, pad)), np.pad(j, (0, pad))
    pick = lambda tree, rows: jax.tree_util.tree_map(lambda f: f[rows], tree)
    scores = _combine_batch(metric, params, pick(query, i), pick(key, j))
    out.append(np.asarray(scores)[:batch_size - pad])
  return np.concatenate(out) if out else np.zeros((0,), np.float32)


@functools.partial(jax.jit, static_argnames=("metric",))
def _combine_batch(metric: LocalMetric, params, query: Any,
                   key: Any) -> jax.Array:
  return metric.combine(params, query, key)


def accuracy_by_class(scores: np.ndarray, label: np.ndarray, code: np.ndarray,
                      max_k: int) -> dict[str, float]:
  """Classifies scores to the nearest label level and reports accuracy.

  Levels are 0, 1/K, ..., 1 and 2; a near pair (k steps, distinct frames)
  counts as correct when it lands on any near level (0 < level <= 1), so
  for K > 1 the "near" accuracy is "neighbour vs. not".
  Keys: same, near, far, identical_step (k-step pairs of identical frames),
  accuracy (balanced mean over same / near / far, the distinct-frame classes).
  """
  levels = np.array([0.0] + [k / max_k for k in range(1, max_k + 1)] + [2.0])
  nearest = levels[np.argmin(np.abs(scores[:, None] - levels[None]), axis=1)]
  is_same = nearest == 0.0
  is_near = (nearest > 0.0) & (nearest <= 1.0)
  is_far = nearest == 2.0
  out = {}
  for name, c, ok in (("same", 0, is_same), ("near", 1, is_near),
                      ("far", 2, is_far), ("identical_step", 3, is_same)):
    sel = code == c
    if np.any(sel):
      out[name] = float(np.mean(ok[sel]))
  out["accuracy"] = float(np.mean([out[k] for k in ("same", "near", "far")
                                   if k in out]))
  return out
