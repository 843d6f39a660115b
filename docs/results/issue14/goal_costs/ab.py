"""The closed-loop agent's steps, A/B across two trees: every output of
200 lockstep steps of B = 100 episodes on a synthetic teleport-sized
agent (3 970 nodes of 4-D states, 16 neighbours each, latent 64, the
OGBench config's nets with fresh weights), per planner and head, written
to OUT.npz with the median step time and the driver's setup time (the
per-episode tables it makes before the first step).

  python docs/results/issue14/goal_costs/ab.py OUT.npz   # from a tree's root
  python docs/results/issue14/goal_costs/ab.py --compare A.npz B.npz
"""

import sys
import time

import numpy as np


def run(out_path):
  import jax
  import jax.numpy as jnp
  from experiments.configs import ogbench as ogbench_configs
  from p2v_jax import agent as agent_lib
  from p2v_jax import controller as controller_lib
  from p2v_jax import heads
  from p2v_jax import models
  from p2v_jax import plan2vec as p2v_lib
  from p2v_jax.graph import Graph

  rng = np.random.default_rng(0)
  n, k, b, steps = 3970, 16, 100, 200
  node_obs = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
  sq = ((node_obs[:, None, :2] - node_obs[None, :, :2]) ** 2).sum(-1)
  np.fill_diagonal(sq, np.inf)
  idx = np.argsort(sq, 1)[:, :k].astype(np.int32)
  cost = np.sqrt(np.take_along_axis(sq, idx, 1)).astype(np.float32) * 10
  graph = Graph(idx=jnp.asarray(idx), cost=jnp.asarray(cost),
                mask=jnp.ones((n, k), bool))
  config = ogbench_configs.get_config("pointmaze-teleport-navigate-v0")
  metric, lm_params = models.build_local_metric(config, node_obs, 0)
  actions = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
  control_net, control_params = controller_lib.build(
      node_obs, actions, tuple(config.controller.hidden), 30, 2)
  # a random walk of observations near the nodes, the same in both trees
  start = node_obs[rng.integers(n, size=b)]
  obs_seq = (start[None] + np.cumsum(
      rng.normal(0, 0.01, (steps, b, 4)), 0)).astype(np.float32)
  goal_obs = node_obs[rng.integers(n, size=b)] + 0.01
  out = {}
  for head in ("l2", "mrn", "iqe"):
    config.plan2vec.head = head
    net, params = models.build_embedding(config, node_obs, 1)
    node_emb = p2v_lib.embed_nodes(net, params, jnp.asarray(node_obs))
    for planner in ("lookahead", "subgoal"):
      agent = agent_lib.Agent(
          metric=metric, lm_params=lm_params, phi_net=net, phi_params=params,
          controller_net=control_net, controller_params=control_params,
          graph=graph, node_obs=jnp.asarray(node_obs), node_emb=node_emb,
          prefilter=128, lookahead=2, planner=planner,
          distance=heads.get(head, 8))
      t0 = time.perf_counter()
      driver = agent_lib.EpisodeDriver(agent, goal_obs, np.zeros(b, bool))
      jax.block_until_ready((getattr(driver, "goal_costs", None),
                             getattr(driver, "node_costs", None)))
      setup = time.perf_counter() - t0
      times, rows = [], []
      for s in range(steps):
        t0 = time.perf_counter()
        got = driver.step(obs_seq[s], np.ones(b, bool))
        times.append(time.perf_counter() - t0)
        rows.append(np.concatenate([got["node"].astype(np.float32),
                                    got["waypoint"].ravel(),
                                    got["action"].ravel()]))
      name = f"{head}_{planner}"
      out[name] = np.stack(rows)
      out[name + "_seconds"] = np.asarray(np.median(times[5:]))
      out[name + "_setup_seconds"] = np.asarray(setup)
      print(f"{name}: median step {1e3 * np.median(times[5:]):.2f} ms "
            f"(first {times[0]:.2f} s; driver setup {setup:.2f} s)",
            flush=True)
  np.savez(out_path, **out)


def compare(a_path, b_path):
  a, b = np.load(a_path), np.load(b_path)
  for name in sorted(k for k in a.files if not k.endswith("seconds")):
    same = np.array_equal(a[name], b[name])
    ratio = float(b[name + "_seconds"] / a[name + "_seconds"])
    print(f"{name}: outputs {'identical' if same else 'DIFFER'}; "
          f"step {1e3 * a[name + '_seconds']:.2f} -> "
          f"{1e3 * b[name + '_seconds']:.2f} ms ({ratio:.2f}x)")
    if name + "_setup_seconds" in b.files:
      print(f"  {name}: driver setup {float(b[name + '_setup_seconds']):.2f}"
            " s in the second tree")


if __name__ == "__main__":
  if sys.argv[1] == "--compare":
    compare(sys.argv[2], sys.argv[3])
  else:
    sys.path.insert(0, ".")  # this tree's p2v_jax, not the installed one
    import p2v_jax
    print("p2v_jax from", p2v_jax.__file__)
    run(sys.argv[1])
