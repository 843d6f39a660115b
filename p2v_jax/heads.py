"""Distance heads: the learned cost-to-go d(x, g) from two embeddings.

Plan2Vec's head is L2, ||Phi(x) - Phi(g)||, a symmetric metric. The
modern peers use heads that can represent one-way costs (quasimetrics):

- "l2": ||a - b||_2 (Plan2Vec, the default);
- "l1": ||a - b||_1;
- "mrn": metric residual network (Liu et al., 2022): the embedding's
  first half gives a symmetric part ||a_s - b_s||_2, the second half an
  asymmetric part max_i relu(a_i - b_i);
- "iqe": interval quasimetric embedding (Wang & Isola, 2022; QRL's head):
  the embedding is C components of `iqe_component` coordinates; component
  c's cost is the total length of the union of the intervals
  [a_cj, max(a_cj, b_cj)], and d is the mean over components;
- "bilinear": softplus(<a_u, b_v>) of the two halves (the contrastive
  critic's form, CRL): non-negative, but neither d(x, x) = 0 nor the
  triangle inequality holds, which the diagnostics show.

L2, L1, MRN and IQE satisfy d(x, x) = 0, d >= 0 and the triangle
inequality; MRN and IQE need not be symmetric. Each head is one
per-example function of two [d] vectors, batched with `vmap` by callers.
"""

from __future__ import annotations

from collections.abc import Callable
import functools

import jax
import jax.numpy as jnp
import numpy as np

HEADS = ("l2", "l1", "mrn", "iqe", "bilinear")

# distance(a float [d], b float [d]) -> [] float
Distance = Callable[[jax.Array, jax.Array], jax.Array]


def safe_norm(x: jax.Array, axis: int = -1) -> jax.Array:
  """Euclidean norm with a finite (zero) gradient at x = 0."""
  sq = jnp.sum(x**2, axis=axis)
  safe = jnp.where(sq > 0, sq, 1.0)
  return jnp.where(sq > 0, jnp.sqrt(safe), 0.0)


def _check(a: jax.Array, b: jax.Array) -> None:
  if a.ndim != 1 or b.shape != a.shape:
    raise ValueError(f"a head takes two [d] vectors, got {a.shape} and "
                     f"{b.shape}")


def l2(a: jax.Array, b: jax.Array) -> jax.Array:
  _check(a, b)
  return safe_norm(a - b)


def l1(a: jax.Array, b: jax.Array) -> jax.Array:
  _check(a, b)
  return jnp.sum(jnp.abs(a - b))


def mrn(a: jax.Array, b: jax.Array) -> jax.Array:
  """||a_s - b_s|| + max_i relu(a_i - b_i) over the second half."""
  _check(a, b)
  half = a.shape[0] // 2
  symmetric = safe_norm(a[:half] - b[:half])
  asymmetric = jnp.max(jax.nn.relu(a[half:] - b[half:]))
  return symmetric + asymmetric


def interval_union_length(start: jax.Array, end: jax.Array) -> jax.Array:
  """Total length of the union of intervals [start_j, end_j] (end >= start):
  [..., m] floats -> [...].

  In start order each interval adds what sticks out past the furthest end
  of those before it. "Before" is computed pairwise (start_i < start_j,
  ties by index): O(m^2) compares instead of a sort. For m = 8 that ran
  faster than XLA's sort on this project's CPU machines, forward and
  backward; a sorting network of compare-exchanges was fast forward but
  not backward.
  """
  m = start.shape[-1]
  earlier_index = jnp.broadcast_to(
      jnp.arange(m)[:, None] < jnp.arange(m)[None], start.shape + (m,))
  s_i, s_j = start[..., :, None], start[..., None, :]
  before = (s_i < s_j) | ((s_i == s_j) & earlier_index)
  # the furthest end before j, or j's own start when none is before it
  reach = jnp.max(jnp.where(before, end[..., :, None], s_j), axis=-2)
  return jnp.sum(jax.nn.relu(end - reach), axis=-1)


def iqe(a: jax.Array, b: jax.Array, component: int = 8) -> jax.Array:
  """Mean over components of the union length of [a, max(a, b)]."""
  _check(a, b)
  if a.shape[0] % component:
    raise ValueError(f"the iqe head needs a latent size divisible by "
                     f"heads.iqe_component={component}, got {a.shape[0]}")
  a_c = a.reshape(-1, component)
  b_c = b.reshape(-1, component)
  return jnp.mean(interval_union_length(a_c, jnp.maximum(a_c, b_c)))


def bilinear(a: jax.Array, b: jax.Array) -> jax.Array:
  """softplus(<a_u, b_v>): u the first half of a, v the second half of b."""
  _check(a, b)
  half = a.shape[0] // 2
  return jax.nn.softplus(jnp.dot(a[:half], b[half:]))


def check_head(head: str, latent: int, iqe_component: int = 8) -> None:
  """A clear error for a head that cannot run on a `latent`-sized Phi."""
  if head not in HEADS:
    raise ValueError(f"plan2vec.head must be one of {HEADS}, got {head!r}")
  if head in ("mrn", "bilinear") and latent < 2:
    raise ValueError(f"the {head} head splits Phi in two halves; "
                     f"plan2vec.latent={latent} is too small")
  if head == "iqe" and latent % iqe_component:
    raise ValueError(f"the iqe head needs plan2vec.latent={latent} to be a "
                     f"multiple of plan2vec.iqe_component={iqe_component}")


@functools.cache
def get(head: str = "l2", iqe_component: int = 8) -> Distance:
  """The per-example distance of `head`; the same object for the same
  arguments, so jitted callers taking it as a static argument compile
  once."""
  if head not in HEADS:
    raise ValueError(f"plan2vec.head must be one of {HEADS}, got {head!r}")
  if head == "iqe":
    return functools.partial(iqe, component=iqe_component)
  return {"l2": l2, "l1": l1, "mrn": mrn, "bilinear": bilinear}[head]


def from_config(plan2vec_config) -> Distance:
  """The head a `config.plan2vec` asks for (default L2)."""
  return get(plan2vec_config.get("head", "l2"),
             plan2vec_config.get("iqe_component", 8))


def to_goal(distance: Distance, emb: jax.Array, goal: jax.Array
            ) -> jax.Array:
  """d(emb_i, goal) for every row: emb [..., d], goal [d] -> [...]."""
  flat = emb.reshape(-1, emb.shape[-1])
  out = jax.vmap(distance, in_axes=(0, None))(flat, goal)
  return out.reshape(emb.shape[:-1])


def from_source(distance: Distance, source: jax.Array, emb: jax.Array
                ) -> jax.Array:
  """d(source, emb_i) for every row: source [d], emb [..., d] -> [...]."""
  flat = emb.reshape(-1, emb.shape[-1])
  out = jax.vmap(distance, in_axes=(None, 0))(source, flat)
  return out.reshape(emb.shape[:-1])


@functools.partial(jax.jit, static_argnames=("distance",))
def _triples(distance: Distance, x, y, z):
  d = jax.vmap(distance)
  return d(x, y), d(y, z), d(x, z), d(y, x)


def diagnostics(distance: Distance, emb: np.ndarray, samples: int = 4096,
                seed: int = 0, tolerance: float = 1e-5) -> dict[str, float]:
  """What a head's learned distances look like on embeddings `emb` [N, d]:

  - `triangle_violation_rate`: the fraction of sampled triples (x, y, z)
    with d(x, z) > d(x, y) + d(y, z) (beyond `tolerance` relative);
  - `asymmetry`: the mean of |d(x, y) - d(y, x)| / max(d(x, y), d(y, x))
    over sampled pairs with a positive distance;
  - `self_distance`: the mean d(x, x).
  """
  rng = np.random.default_rng(seed)
  idx = rng.integers(0, len(emb), (3, samples))
  x, y, z = (jnp.asarray(emb[i]) for i in idx)
  d_xy, d_yz, d_xz, d_yx = (np.asarray(v, np.float64)
                            for v in _triples(distance, x, y, z))
  scale = np.maximum(np.abs(d_xz), 1e-12)
  violated = d_xz - (d_xy + d_yz) > tolerance * scale
  larger = np.maximum(d_xy, d_yx)
  positive = larger > 1e-12
  asym = np.abs(d_xy - d_yx)[positive] / larger[positive]
  self_d = np.asarray(jax.vmap(distance)(x, x), np.float64)
  return {"triangle_violation_rate": float(violated.mean()),
          "asymmetry": float(asym.mean()) if asym.size else 0.0,
          "self_distance": float(self_d.mean())}
