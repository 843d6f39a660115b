"""Each image VAE convolution's forward and backward pass, four ways: XLA's
Eigen convolution (`xla_options.CONV_PROGRAMS`, what the VAE's step uses),
YNNPACK's (jaxlib's default), and two rewrites as one matmul over 3x3 patches
(`lax.conv_general_dilated_patches`, and nine shifted slices concatenated).
One process, batch 64 (the VAE's), best of 5 rounds of 40 calls.

  python docs/results/issue13/small_programs/conv_layers.py > conv_layers.txt
"""
import time

import jax
import jax.numpy as jnp
import numpy as np

from p2v_jax import xla_options

BATCH = 64
# (side of the input map, in channels, out channels, stride): the encoder's
# three convolutions (after space-to-depth x4), then the decoder's three
LAYERS = [(16, 16, 32, 1), (16, 32, 32, 2), (8, 32, 64, 2),
          (4, 64, 128, 1), (8, 32, 128, 1), (16, 32, 16, 1)]
DIMS = ("NHWC", "HWIO", "NHWC")


def conv(x, w, stride):
  return jax.lax.conv_general_dilated(x, w, (stride, stride), "SAME",
                                      dimension_numbers=DIMS)


def conv_by_patches(x, w, stride):
  patches = jax.lax.conv_general_dilated_patches(
      x, (3, 3), (stride, stride), "SAME", dimension_numbers=DIMS)
  # patch features come channel-major: (C, kh, kw)
  return patches @ w.transpose(2, 0, 1, 3).reshape(-1, w.shape[-1])


def conv_by_slices(x, w, stride):
  side = x.shape[1]
  out = -(-side // stride)
  pad = max((out - 1) * stride + 3 - side, 0)
  lo = pad // 2
  xp = jnp.pad(x, ((0, 0), (lo, pad - lo), (lo, pad - lo), (0, 0)))
  end = (out - 1) * stride + 1
  cols = [xp[:, i:i + end:stride, j:j + end:stride, :]
          for i in range(3) for j in range(3)]
  return jnp.concatenate(cols, -1) @ w.reshape(-1, w.shape[-1])


def time_grad(f, options, x, w, stride):
  loss = lambda x, w: jnp.sum(jax.nn.relu(f(x, w, stride)) ** 2)
  grad = jax.jit(jax.grad(loss, (0, 1)), compiler_options=options)
  out = jax.block_until_ready(grad(x, w))
  rounds = []
  for _ in range(5):
    start = time.perf_counter()
    for _ in range(40):
      out = grad(x, w)
    jax.block_until_ready(out)
    rounds.append((time.perf_counter() - start) / 40)
  return min(rounds) * 1e3, out


def main():
  rng = np.random.default_rng(0)
  ways = (("eigen", conv, xla_options.conv_compiler_options()),
          ("ynnpack", conv, {}), ("patches", conv_by_patches, {}),
          ("slices", conv_by_slices, {}))
  total = dict.fromkeys((name for name, _, _ in ways), 0.0)
  print("| map | in | out | stride | GFLOP (fwd+bwd) | "
        + " | ".join(f"{n} ms (GFLOP/s)" for n, _, _ in ways)
        + " | largest relative difference to eigen |")
  print("|---" * (6 + len(ways)) + "|")
  for side, c_in, c_out, stride in LAYERS:
    x = jnp.asarray(rng.normal(size=(BATCH, side, side, c_in)), jnp.float32)
    w = jnp.asarray(rng.normal(size=(3, 3, c_in, c_out)) * 0.1, jnp.float32)
    flops = 3 * 2 * BATCH * (side // stride) ** 2 * 9 * c_in * c_out
    cells, worst, reference = [], 0.0, None
    for name, f, options in ways:
      ms, out = time_grad(f, options, x, w, stride)
      if reference is None:
        reference = out
      for a, b in zip(out, reference):
        worst = max(worst, float(jnp.max(jnp.abs(a - b))
                                 / jnp.max(jnp.abs(b))))
      total[name] += ms
      cells.append(f"{ms:.2f} ({flops / ms / 1e6:.0f})")
    print(f"| {side}x{side} | {c_in} | {c_out} | {stride} | {flops / 1e9:.3f} | "
          + " | ".join(cells) + f" | {worst:.1e} |")
  print("\nsum over the six layers, ms: "
        + ", ".join(f"{k} {v:.2f}" for k, v in total.items()))


if __name__ == "__main__":
  main()
