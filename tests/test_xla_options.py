"""xla_options.CONV_PROGRAMS: convolutions leave YNNPACK, nothing else moves."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from p2v_jax import xla_options

pytestmark = pytest.mark.skipif(jax.default_backend() != "cpu",
                                reason="the option is XLA:CPU's")

_DN = ("NHWC", "HWIO", "NHWC")


def _compiled_text(fn, args, options):
  text = jax.jit(fn, compiler_options=options).lower(*args).compile().as_text()
  return re.sub(r", metadata=\{[^}]*\}", "", text)


def _ynn_fused_ops(text):
  """The opcodes inside each computation a YNNPACK fusion calls."""
  bodies = {m.group(1): m.group(2) for m in re.finditer(
      r"^%(\S+) \(.*?\n(.*?)^\}", text, re.MULTILINE | re.DOTALL)}
  called = re.findall(r"calls=%([^,\s]+), backend_config=\{\"fusion_config\":"
                      r"\{\"kind\":\"__ynn_fusion\"", text)
  return [set(re.findall(r"= \S+ ([\w-]+)\(", bodies[name])) for name in called]


def _conv(x, w):
  return jax.lax.conv_general_dilated(x, w, (1, 1), "SAME",
                                      dimension_numbers=_DN)


def test_a_program_without_convolutions_compiles_to_the_same_hlo_and_bits():
  rng = np.random.default_rng(0)
  a = rng.normal(size=(512, 64)).astype(np.float32)
  w = rng.normal(size=(64, 64)).astype(np.float32)

  def mlp(a, w):  # dots, an elementwise tail and two reductions
    h = jnp.tanh(jax.nn.relu(a @ w) @ w)
    return jax.nn.softmax(jnp.sum(h, axis=0)) + jnp.max(h, axis=1).mean()

  assert (_compiled_text(mlp, (a, w), xla_options.CONV_PROGRAMS)
          == _compiled_text(mlp, (a, w), {}))
  np.testing.assert_array_equal(
      jax.jit(mlp, compiler_options=xla_options.CONV_PROGRAMS)(a, w),
      jax.jit(mlp)(a, w))


def test_convolutions_leave_ynnpack_and_agree_to_rounding():
  rng = np.random.default_rng(1)
  x = rng.random((8, 16, 16, 32), np.float32)
  w = rng.random((3, 3, 32, 16), np.float32)
  default = _compiled_text(_conv, (x, w), {})
  ours = _compiled_text(_conv, (x, w), xla_options.CONV_PROGRAMS)
  # the default wraps the convolution in a YNNPACK fusion; ours does not
  assert any("convolution" in ops for ops in _ynn_fused_ops(default))
  assert not _ynn_fused_ops(ours) and " convolution(" in ours
  np.testing.assert_allclose(
      jax.jit(_conv, compiler_options=xla_options.CONV_PROGRAMS)(x, w),
      jax.jit(_conv)(x, w), rtol=1e-5)


def test_the_gradient_of_a_conv_net_keeps_its_dots_on_ynnpack():
  rng = np.random.default_rng(2)
  x = rng.random((4, 8, 8, 16), np.float32)
  w = rng.random((3, 3, 16, 8), np.float32) * 0.1
  d = rng.random((8 * 8 * 8, 4), np.float32)

  def loss(w, d):
    return jnp.sum((_conv(x, w).reshape(4, -1) @ d) ** 2)

  grad = jax.grad(loss, argnums=(0, 1))
  text = _compiled_text(grad, (w, d), xla_options.CONV_PROGRAMS)
  fused = _ynn_fused_ops(text)
  assert any("dot" in ops for ops in fused)  # the dense layer's two dots
  assert not any("convolution" in ops for ops in fused)
  assert text.count(" convolution(") == 2  # forward and weight gradient
  for ours, theirs in zip(
      jax.jit(grad, compiler_options=xla_options.CONV_PROGRAMS)(w, d),
      jax.jit(grad)(w, d)):
    np.testing.assert_allclose(ours, theirs, rtol=1e-4)


def test_the_option_is_given_on_cpu_only(monkeypatch):
  assert xla_options.conv_compiler_options() == dict(xla_options.CONV_PROGRAMS)
  monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
  assert xla_options.conv_compiler_options() == {}
