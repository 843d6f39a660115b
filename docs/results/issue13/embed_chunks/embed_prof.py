import time, functools, jax, jax.numpy as jnp, numpy as np
from p2v_jax import pipeline, models, plan2vec as p2v
from experiments.configs import nav
cfg = nav.get_config("c_maze_state")
ds = np.load("/work/runs/state_head/dataset.npz")
inputs = jnp.asarray(ds["obs"][:10000].astype(np.float32))
net, params = models.build_embedding(cfg, np.asarray(inputs), 7)
for cs in (1024, 2048, 4096, 5000, 8192, 10000):
  f = jax.jit(lambda p, o, cs=cs: p2v.embed_all(net, p, o, chunk_size=cs))
  f(params, inputs).block_until_ready()
  ts=[]
  for _ in range(20):
    t=time.perf_counter(); f(params, inputs).block_until_ready(); ts.append(time.perf_counter()-t)
  print(cs, f"{np.median(ts)*1e3:.2f} ms median, {min(ts)*1e3:.2f} min", flush=True)
