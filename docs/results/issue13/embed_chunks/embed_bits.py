"""Phi of 10 000 c_maze states under five chunkings of embed_all: bit-identical?
  python embed_bits.py WORKDIR   (a finished c_maze_state run)"""
import sys
import jax, jax.numpy as jnp, numpy as np
from p2v_jax import models, plan2vec as p2v
from experiments.configs import nav
cfg = nav.get_config("c_maze_state")
ds = np.load(sys.argv[1] + "/dataset.npz")
inputs = jnp.asarray(ds["obs"][:10000].astype(np.float32))
net, params = models.build_embedding(cfg, np.asarray(inputs), 7)
outs = {cs: np.asarray(jax.jit(lambda p, o, cs=cs: p2v.embed_all(net, p, o, chunk_size=cs))(params, inputs)) for cs in (1024, 5000, 8192, 10000, 16384)}
ref = outs[8192]
for cs, o in outs.items(): print(cs, np.array_equal(o, ref), np.abs(o-ref).max())
