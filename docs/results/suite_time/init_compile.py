"""Seconds to build the default networks in a fresh process, with flax's
initialisers and with p2v_jax.initializers (no compile cache), and whether
the parameters are the same bits.

  python docs/results/suite_time/init_compile.py > docs/results/suite_time/init_compile.txt

Each (network, initialisers) pair runs in its own interpreter, so every
compile is a first compile, as in a clean clone; the pairs alternate.
"""

import json
import os
import subprocess
import sys

CHILD = r"""
import hashlib, json, sys, time
import jax, numpy as np
from flax import nnx
from experiments.configs import nav
from p2v_jax import initializers, models
from p2v_jax.baselines import vae_nets
network, which = sys.argv[1], sys.argv[2]
if which == "flax":
  initializers.lecun_normal = nnx.initializers.lecun_normal()
  initializers.zeros = nnx.initializers.zeros_init()
rng = np.random.default_rng(0)
images = rng.integers(0, 256, (20, 64, 64), dtype=np.uint8)
states = rng.normal(size=(20, 2)).astype(np.float32)
jax.block_until_ready(jax.numpy.zeros(1))  # the backend up before timing
start = time.perf_counter()
if network == "state_local_metric":
  params = models.build_local_metric(nav.get_config("c_maze_state"), states, 0)[1]
elif network == "state_phi":
  params = models.build_embedding(nav.get_config("c_maze_state"), states, 7)[1]
elif network == "image_local_metric":
  params = models.build_local_metric(nav.get_config("c_maze_image"), images, 0)[1]
else:
  params = nnx.split(vae_nets.ImageVAE(np.full((64, 64, 1), 0.3, np.float32),
                                       rngs=nnx.Rngs(5)), nnx.Param, ...)[1]
leaves = [np.asarray(x) for x in jax.tree_util.tree_leaves(params)]
seconds = time.perf_counter() - start
digest = hashlib.sha256(b"".join(x.tobytes() for x in leaves)).hexdigest()
print(json.dumps({"seconds": seconds, "sha256": digest, "leaves": len(leaves)}))
"""

ENV = {k: v for k, v in os.environ.items()
       if not k.startswith(("JAX_", "XLA_"))}  # no cache, no flags

NETWORKS = ("state_local_metric", "state_phi", "image_local_metric",
            "image_vae")


def run(network: str, which: str) -> dict:
  out = subprocess.run([sys.executable, "-c", CHILD, network, which],
                       check=True, capture_output=True, text=True,
                       env=ENV)
  return json.loads(out.stdout.strip().splitlines()[-1])


def main(repeats: int = 2) -> None:
  print("| network | parameter leaves | flax's initialisers (s) | "
        "p2v_jax.initializers (s) | same bits |")
  print("|---|---|---|---|---|")
  for network in NETWORKS:
    rows = {"flax": [], "ours": []}
    for _ in range(repeats):
      for which, found in rows.items():
        found.append(run(network, which))
    same = len({r["sha256"] for r in rows["flax"] + rows["ours"]}) == 1
    fmt = lambda rs: " / ".join(f"{r['seconds']:.2f}" for r in rs)
    print(f"| {network} | {rows['ours'][0]['leaves']} | {fmt(rows['flax'])} "
          f"| {fmt(rows['ours'])} | {'yes' if same else 'NO'} |", flush=True)


if __name__ == "__main__":
  main()
