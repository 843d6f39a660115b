"""All-pairs search speed against (chunk_size, key_block) on 10 000 random
states, random-init metric (timing only): python block_sizes.py C,KB ...
Run with XLA_FLAGS=--xla_force_host_platform_device_count=2 for a 2-device mesh."""
import time, sys, numpy as np, jax
from p2v_jax import local_metric as lm, nets, neighbors, mesh as mesh_lib
rng=np.random.default_rng(0); n=10000
obs=rng.uniform(-1,1,(n,2)).astype(np.float32)
net,params=nets.init_network(lambda r: nets.StatePairMetric(2,obs.mean(0),obs.std(0),rngs=r),0)
metric=lm.LocalMetric(net)
forced=np.full((n,2),-1,np.int32)
flops=metric.pair_flops(params)
m=mesh_lib.data_mesh() if len(jax.devices())>1 else None
print("devices",len(jax.devices()))
for spec in sys.argv[1:]:
  c,kb=map(int,spec.split(","))
  f=lambda c=c, kb=kb: neighbors.search_neighbors(metric,params,obs,forced,num_neighbors=128,radius=1.0,chunk_size=c,key_block=kb,mesh=m)
  f(); t=time.perf_counter(); f(); dt=time.perf_counter()-t
  print(spec, f"{n*n/dt/1e6:.1f} Mpairs/s {n*n/dt*flops/1e9:.0f} GF", flush=True)
