"""p2v_jax/initializers.py: flax's default initialisers, bit for bit, with
one compile per power-of-two size class instead of one per shape."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

from experiments.configs import nav
from p2v_jax import initializers
from p2v_jax import models
from p2v_jax.baselines import vae_nets

FLAX_LECUN = nnx.initializers.lecun_normal()

SHAPES = [(2, 128), (128, 4), (1024, 128), (64, 64), (7, 5), (1, 1),
          (100, 37), (3, 3, 16, 32), (3, 3, 32, 17), (13, 3, 3, 1),
          (3, 3, 64, 128), (8, 2000), (2, 3, 4, 5, 6)]


@pytest.mark.parametrize("shape", SHAPES)
def test_lecun_normal_is_flax_bit_for_bit(shape):
  rngs = nnx.Rngs(len(shape) + shape[-1])
  for key in (rngs.params(), jax.random.PRNGKey(shape[0])):
    ours = np.asarray(initializers.lecun_normal(key, shape))
    flax = np.asarray(FLAX_LECUN(key, shape))
    assert ours.shape == shape and ours.dtype == np.float32
    np.testing.assert_array_equal(ours, flax)


def test_other_keys_and_dtypes_go_to_flax(compile_log):
  rbg = jax.random.key(3, impl="rbg")
  with compile_log() as names:
    ours = initializers.lecun_normal(rbg, (6, 5))
  assert not any("_scaled_draws" in name for name in names)
  np.testing.assert_array_equal(ours, FLAX_LECUN(rbg, (6, 5)))
  key = jax.random.key(4)
  half = initializers.lecun_normal(key, (6, 5), jnp.bfloat16)
  assert half.dtype == jnp.bfloat16
  np.testing.assert_array_equal(np.asarray(half, np.float32),
                                np.asarray(FLAX_LECUN(key, (6, 5),
                                                      jnp.bfloat16),
                                           np.float32))


def _leaves_with_flax_defaults(monkeypatch, build):
  """`build()`'s parameter leaves with flax's own initialisers."""
  with monkeypatch.context() as patch:
    patch.setattr(initializers, "lecun_normal", FLAX_LECUN)
    patch.setattr(initializers, "zeros", nnx.initializers.zeros_init())
    return jax.tree_util.tree_leaves(build())


@pytest.mark.parametrize("name", ["c_maze_state", "c_maze_image"])
def test_networks_get_flax_parameters(monkeypatch, name):
  config = nav.get_config(name)
  rng = np.random.default_rng(0)
  obs = (rng.integers(0, 256, (20, 64, 64), dtype=np.uint8)
         if "image" in name else rng.normal(size=(20, 2)).astype(np.float32))
  builds = [lambda: models.build_local_metric(config, obs, 3)[1]]
  if "image" in name:
    mean = np.full((64, 64, 1), 0.3, np.float32)
    builds.append(lambda: nnx.split(vae_nets.ImageVAE(
        mean, rngs=nnx.Rngs(5)), nnx.Param, ...)[1])
  else:
    builds.append(lambda: models.build_embedding(config, obs, 7)[1])
  for build in builds:
    ours = jax.tree_util.tree_leaves(build())
    theirs = _leaves_with_flax_defaults(monkeypatch, build)
    assert len(ours) == len(theirs) > 4
    for a, b in zip(ours, theirs):
      np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_one_compile_per_size_class(compile_log):
  key = jax.random.key(0)
  # size classes no other test draws from (this process may have run them)
  initializers.lecun_normal(key, (300, 500))  # 150 000 -> 262 144
  with compile_log() as names:
    for shape in [(3, 3, 100, 160), (140000, 1), (2, 70001), (512, 512)]:
      initializers.lecun_normal(key, shape)  # all in (131 072, 262 144]
    initializers.lecun_normal(key, (600, 500))  # 300 000 -> 524 288
  assert names == ["jit(_scaled_draws)"], names  # and no compile per shape
  assert initializers.MIN_DRAW >= 1024 * 128  # the default nets' largest
  with compile_log() as names:  # every smaller kernel: one shared class
    for shape in [(3, 3, 16, 32), (2, 128), (1024, 128), (7, 5)]:
      initializers.lecun_normal(key, shape)
  assert len(names) <= 1, names
