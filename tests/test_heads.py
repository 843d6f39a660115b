"""Distance heads: their defining properties on random inputs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from p2v_jax import heads


def random_triples(dim=16, n=400, scale=1.0, seed=0):
  rng = np.random.default_rng(seed)
  return (jnp.asarray(scale * rng.normal(size=(n, dim)), jnp.float32)
          for _ in range(3))


@pytest.mark.parametrize("name", ["l2", "l1", "mrn", "iqe"])
def test_quasimetric_heads_satisfy_their_axioms(name):
  x, y, z = random_triples()
  d = jax.vmap(heads.get(name))
  d_xy, d_yz, d_xz = np.asarray(d(x, y)), np.asarray(d(y, z)), np.asarray(
      d(x, z))
  np.testing.assert_allclose(np.asarray(d(x, x)), 0.0, atol=1e-6)
  assert (d_xy >= 0).all() and (d_xz >= 0).all()
  assert (d_xz <= d_xy + d_yz + 1e-5 * (1 + d_xz)).all()
  assert (d_xy > 0).all()  # random points are apart


@pytest.mark.parametrize("name,symmetric", [("l2", True), ("l1", True),
                                            ("mrn", False), ("iqe", False)])
def test_which_heads_are_symmetric(name, symmetric):
  x, y, _ = random_triples()
  d = jax.vmap(heads.get(name))
  gap = np.abs(np.asarray(d(x, y)) - np.asarray(d(y, x)))
  if symmetric:
    np.testing.assert_allclose(gap, 0.0, atol=1e-5)
  else:
    assert gap.max() > 0.1


def test_bilinear_has_neither_identity_nor_triangle():
  """Checked as such: the bilinear critic is no (quasi)metric."""
  x, y, z = random_triples(scale=2.0)
  d = jax.vmap(heads.get("bilinear"))
  assert (np.asarray(d(x, y)) >= 0).all()
  assert np.asarray(d(x, x)).max() > 0.5
  violated = np.asarray(d(x, z)) > np.asarray(d(x, y)) + np.asarray(d(y, z))
  assert violated.mean() > 0.05
  stats = heads.diagnostics(heads.get("bilinear"), np.asarray(x))
  assert stats["triangle_violation_rate"] > 0.05
  assert stats["self_distance"] > 0.5


def test_interval_union_length_against_brute_force():
  rng = np.random.default_rng(1)
  grid = np.linspace(-8, 8, 160001)
  for _ in range(20):
    start = rng.normal(size=6)
    end = start + np.abs(rng.normal(size=6)) * (rng.random(6) < 0.7)
    covered = ((grid[None] >= start[:, None])
               & (grid[None] <= end[:, None])).any(0)
    brute = covered.mean() * 16.0
    got = float(heads.interval_union_length(jnp.asarray(start),
                                            jnp.asarray(end)))
    assert abs(got - brute) < 2e-3


def test_iqe_by_hand():
  # one component of two coordinates: intervals [0, 2] and [1, 1.5]
  iqe = heads.get("iqe", iqe_component=2)
  d = float(iqe(jnp.array([0.0, 1.0]), jnp.array([2.0, 1.5])))
  np.testing.assert_allclose(d, 2.0, rtol=1e-6)
  # disjoint [0, 1] and [3, 4]; the way back is free
  a, b = jnp.array([0.0, 3.0]), jnp.array([1.0, 4.0])
  np.testing.assert_allclose(float(iqe(a, b)), 2.0, rtol=1e-6)
  np.testing.assert_allclose(float(iqe(b, a)), 0.0, atol=1e-7)
  # two components: the mean
  d = float(heads.get("iqe", iqe_component=1)(jnp.array([0.0, 0.0]),
                                              jnp.array([1.0, 3.0])))
  np.testing.assert_allclose(d, 2.0, rtol=1e-6)


def test_mrn_by_hand():
  a = jnp.array([0.0, 0.0, 2.0, 0.0])
  b = jnp.array([3.0, 4.0, 0.0, 1.0])
  np.testing.assert_allclose(float(heads.mrn(a, b)), 5.0 + 2.0, rtol=1e-6)
  np.testing.assert_allclose(float(heads.mrn(b, a)), 5.0 + 1.0, rtol=1e-6)


def test_heads_are_differentiable_at_coincident_points():
  for name in ("l2", "mrn", "iqe"):
    grad = jax.grad(heads.get(name), argnums=(0, 1))(jnp.ones(8),
                                                      jnp.ones(8))
    assert all(np.isfinite(np.asarray(g)).all() for g in grad)


def test_diagnostics_of_a_metric():
  x, _, _ = random_triples(dim=8)
  stats = heads.diagnostics(heads.get("l2"), np.asarray(x), samples=1000)
  assert stats["triangle_violation_rate"] == 0.0
  assert stats["asymmetry"] < 1e-5
  assert heads.diagnostics(heads.get("mrn"), np.asarray(x),
                           samples=1000)["asymmetry"] > 0.05


def test_bad_heads_are_refused():
  with pytest.raises(ValueError, match="plan2vec.head"):
    heads.get("cosine")
  with pytest.raises(ValueError, match="multiple of"):
    heads.check_head("iqe", 12, 8)
  with pytest.raises(ValueError, match="too small"):
    heads.check_head("mrn", 1)
  with pytest.raises(ValueError, match="two"):
    heads.l2(jnp.ones((2, 3)), jnp.ones((2, 3)))
