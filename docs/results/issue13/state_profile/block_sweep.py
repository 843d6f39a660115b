"""All-pairs search speed against (chunk_size, key_block), the trained c_maze
state metric of a finished run, rounds one after another; graphs compared bitwise.
  python block_sweep.py WORKDIR C,KB ..."""
import sys, time, numpy as np
from p2v_jax import pipeline, neighbors, metric_writer

from experiments.configs import nav
cfg = nav.get_config("c_maze_state"); cfg.eval.closed_loop_episodes = 0; cfg.agent.practice_episodes = 0
wd = sys.argv[1]; specs = sys.argv[2:]
writer = metric_writer.MetricWriter(wd + "/metrics.jsonl", enabled=False)
ds = pipeline.load_dataset(cfg, wd, None); train_ds = pipeline.without_ground_truth(ds)
metric, params, _ = pipeline.train_local_metric(cfg, train_ds, wd, writer)
forced = neighbors.trajectory_neighbors(train_ds.prev_index(), train_ds.next_index())
n = len(train_ds.obs); ref = None; times = {s: [] for s in specs}
for rep in range(2):
  for spec in specs:
    c, kb = map(int, spec.split(","))
    t = time.perf_counter()
    out = neighbors.search_neighbors(metric, params, train_ds.obs, forced, num_neighbors=128, radius=1.0,
        min_neighbors=8, fallback_radius=1.5, chunk_size=c, key_block=kb)
    dt = time.perf_counter() - t; times[spec].append(dt)
    if ref is None: ref = out
    same = all(np.array_equal(out[k], ref[k]) for k in ("idx", "score", "valid"))
    print(f"rep {rep} {spec}: {dt:.2f} s, {n*n/dt/1e6:.2f} M pairs/s, same as {specs[0]}: {same}", flush=True)
for s, ts in times.items(): print(f"{s}: best {min(ts):.2f} s ({n*n/min(ts)/1e6:.2f} M pairs/s)")
