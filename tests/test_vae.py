"""VAE baseline: shapes, learning on easy synthetic data, determinism,
no recompiles in encode_all, and loud failures."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
import scipy.stats

from p2v_jax.baselines import vae
from p2v_jax.baselines import vae_nets
from p2v_jax.metric_writer import MetricWriter


def squares(n: int, seed: int = 0, side: int = 64,
            size: int = 8) -> np.ndarray:
  """uint8 [n, side, side]: a white square at a random place on black."""
  rng = np.random.default_rng(seed)
  obs = np.zeros((n, side, side), np.uint8)
  corners = rng.integers(0, side - size + 1, size=(n, 2))
  for frame, (r, c) in zip(obs, corners):
    frame[r:r + size, c:c + size] = 255
  return obs


def line_states(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
  """Points on a line segment in 3-D: (float32 [n, 3] states, [n] position)."""
  rng = np.random.default_rng(seed)
  u = rng.uniform(-1.0, 1.0, n)
  direction = np.array([0.6, -0.8, 0.3])
  states = u[:, None] * direction + np.array([0.2, 0.1, -0.5])
  return states.astype(np.float32), u


@pytest.fixture(scope="module")
def image_result():
  obs = squares(400)
  return obs, vae.train_vae(obs, steps=100, steps_per_call=5, batch_size=32,
                            seed=0)


@pytest.mark.slow
def test_image_vae_learns_and_has_the_right_shapes(image_result):
  obs, result = image_result
  assert result.kind == "image" and result.obs_shape == (64, 64)
  assert set(result.metrics) == set(vae.METRIC_KEYS)
  assert all(np.isfinite(v) for v in result.metrics.values())
  before = result.init_metrics["recon_loss"]
  after = result.metrics["recon_loss"]
  assert after < 0.8 * before, (before, after)
  z = np.asarray(result.encode_mean(obs[:7]))
  assert z.shape == (7, 2) and z.dtype == np.float32
  recon = vae.reconstructions(result, obs[:5])
  assert recon.shape == (5, 64, 64) and recon.dtype == np.uint8
  drawn = vae.samples(result, 6, seed=1)
  assert drawn.shape == (6, 64, 64) and drawn.dtype == np.uint8
  assert len(result.holdout_idx) == 40


@pytest.mark.slow
def test_encode_all_pads_without_recompiling(image_result, compile_log):
  obs, result = image_result
  first = vae.encode_all(result, obs[:300], chunk=128)
  assert first.shape == (300, 2) and first.dtype == np.float32
  np.testing.assert_allclose(
      first[:128], np.asarray(result.encode_mean(obs[:128])), atol=1e-5)
  with compile_log() as names:
    second = vae.encode_all(result, obs[:201], chunk=128)
  assert names == [], names
  assert second.shape == (201, 2)
  np.testing.assert_allclose(second, first[:201], atol=1e-5)


@pytest.mark.slow
def test_state_vae_latent_is_monotonic_in_position():
  states, u = line_states(2000)
  result = vae.train_vae(states, seed=0)
  assert result.kind == "state"
  assert result.metrics["recon_loss"] < result.init_metrics["recon_loss"]
  z = vae.encode_all(result, states)
  assert z.shape == (2000, 2) and z.dtype == np.float32
  rho = max(abs(scipy.stats.spearmanr(z[:, k], u)[0]) for k in range(2))
  assert rho > 0.9, rho
  back = vae.reconstructions(result, states[:10])
  assert back.shape == (10, 3) and back.dtype == np.float32
  assert vae.samples(result, 4).shape == (4, 3)


@pytest.mark.slow
def test_same_seed_gives_identical_encodings():
  states, _ = line_states(500)
  kw = dict(steps=20, steps_per_call=10)
  a = vae.encode_all(vae.train_vae(states, seed=3, **kw), states)
  b = vae.encode_all(vae.train_vae(states, seed=3, **kw), states)
  c = vae.encode_all(vae.train_vae(states, seed=4, **kw), states)
  np.testing.assert_array_equal(a, b)
  assert not np.allclose(a, c)


def test_non_finite_input_and_loss_raise():
  states, _ = line_states(100)
  states[17, 1] = np.nan
  with pytest.raises(ValueError, match="non-finite"):
    vae.train_vae(states, steps=10)
  with pytest.raises(ValueError, match="uint8"):
    vae.train_vae(np.zeros((10, 64, 64), np.float32), steps=10)
  states, _ = line_states(100)
  # A likelihood std of 1e-30 overflows the squared error to inf.
  with pytest.raises(FloatingPointError, match="loss"):
    vae.train_vae(states, steps=10, steps_per_call=10, obs_std=1e-30)


def test_writer_gets_a_row_per_chunk(tmp_path):
  states, _ = line_states(200)
  path = tmp_path / "metrics.jsonl"
  vae.train_vae(states, steps=30, steps_per_call=10, seed=0,
                writer=MetricWriter(path))
  with open(path) as f:
    rows = [json.loads(line) for line in f]
  assert [(r["stage"], r["step"]) for r in rows] == [("vae", 10), ("vae", 20),
                                                     ("vae", 30)]
  assert set(rows[0]) == {"stage", "step", "vae/loss", "vae/recon_loss",
                          "vae/kl"}


def test_bernoulli_nll_matches_optax_in_value_and_gradient():
  rng = np.random.default_rng(0)
  logits = np.concatenate([rng.normal(0.0, 3.0, 500),
                           [-80.0, -30.0, -1e-7, 0.0, 1e-7, 30.0, 80.0]])
  target = np.concatenate([rng.uniform(0.0, 1.0, 250),
                           rng.integers(0, 2, 257).astype(np.float64)])
  logits, target = (jnp.asarray(a, jnp.float32) for a in (logits, target))
  ours = vae_nets.bernoulli_nll(logits, target)
  ref = optax.sigmoid_binary_cross_entropy(logits, target)
  np.testing.assert_allclose(ours, ref, rtol=1e-6, atol=1e-6)

  def grads(fn):
    return jax.grad(lambda x, t: jnp.sum(jnp.cos(fn(x, t))),
                    argnums=(0, 1))(logits, target)

  for got, want in zip(grads(vae_nets.bernoulli_nll),
                       grads(optax.sigmoid_binary_cross_entropy)):
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
  assert np.all(np.isfinite(grads(vae_nets.bernoulli_nll)[0]))
