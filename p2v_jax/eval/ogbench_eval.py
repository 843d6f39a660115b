"""Closed-loop evaluation in OGBench's simulator, as OGBench evaluates.

OGBench's protocol (its `impls/utils/evaluation.py` and `locomaze/maze.py`):
for each of the env's 5 evaluation tasks, `reset(options=dict(task_id=i))`
places the agent at the task's start cell and the goal at its goal cell,
each with uniform noise of +-1 unit; the episode ends on success (the
point within `goal_tol` = 1.0 of the goal; the env terminates) or after
the env's step limit (1 000); success is the last step's
`info["success"]`. This module runs all episodes of a batch in lockstep,
one env per episode, with one jitted agent call per step.

Validation episodes (for choosing settings) use other (start, goal) cell
pairs, drawn with their own seed among the cells OGBench's `-val.npz` data
visits, as far apart as the tasks are, never one of the 5 tasks.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence

import jax.numpy as jnp
import numpy as np

from p2v_jax import planning
from p2v_jax.agent import Agent, EpisodeDriver

NUM_TASKS = 5


def run_episodes(make_env: Callable[[], object], agent: Agent,
                 options: Sequence[dict], seed: int, mode: str,
                 patience: int = 50, envs: list | None = None,
                 progress: str = "", record: bool = False
                 ) -> dict[str, np.ndarray]:
  """Runs one episode per entry of `options` (passed to env.reset).

  Args:
    make_env: builds one OGBench env (TimeLimit-wrapped, as OGBench's).
    agent: the agent; mode: one of agent.MODES.
    seed: seeds numpy's global RNG (the env draws its start/goal noise
      from it) and each env's own.

  Returns:
    success bool [B], steps int [B], planned bool [B] (switched to the
    planner), final_distance float [B] (ground truth, for reports); with
    `record`, also xy float [B, T, 2] (ground truth, NaN once an episode
    has ended), waypoint float [B, T, D], node int [B, T] (where it
    localised; -1 once ended) and goal_xy float [B, 2], for figures and
    diagnosis.
  """
  b = len(options)
  if envs is None:
    envs = [make_env() for _ in range(b)]
  np.random.seed(seed)
  obs, goals = [], []
  for i, (env, opt) in enumerate(zip(envs, options, strict=True)):
    ob, info = env.reset(seed=seed * 100003 + i, options=dict(opt))
    obs.append(ob)
    goals.append(info["goal"])
  obs, goals = np.asarray(obs, np.float32), np.asarray(goals, np.float32)
  driver = EpisodeDriver(agent, goals, np.full(b, mode == "plan"))
  best = np.full(b, np.inf)
  since_best = np.zeros(b, np.int64)
  active = np.ones(b, bool)
  success = np.zeros(b, bool)
  steps = np.zeros(b, np.int64)
  final_xy = np.zeros((b, 2))
  trace_xy, trace_waypoint, trace_node = [], [], []
  start = time.perf_counter()
  t = 0
  while active.any():
    out = driver.step(obs, active)
    if record:
      trace_xy.append(np.where(active[:, None], np.asarray(
          [env.unwrapped.get_xy() for env in envs]), np.nan))
      trace_waypoint.append(np.where(active[:, None], out["waypoint"],
                                     np.nan))
      trace_node.append(np.where(active, out["node"], -1))
    if mode == "greedy_then_plan":
      improved = out["phi_to_goal"] < best - 1e-6
      best = np.where(improved, out["phi_to_goal"], best)
      since_best = np.where(improved, 0, since_best + 1)
      driver.use_plan |= since_best >= patience
    for i in np.nonzero(active)[0]:
      ob, _, terminated, truncated, info = envs[i].step(out["action"][i])
      obs[i] = ob
      steps[i] += 1
      if terminated or truncated:
        active[i] = False
        success[i] = bool(info["success"])
        final_xy[i] = info["xy"]
    t += 1
    if progress and t % 250 == 0:
      print(f"[{progress}] step {t}: {int(success.sum())}/{b} reached, "
            f"{int(active.sum())} running ({time.perf_counter() - start:.0f}"
            " s)", file=sys.stderr, flush=True)
  goal_xy = np.asarray([env.unwrapped.cur_goal_xy for env in envs])
  out = dict(success=success, steps=steps, planned=driver.use_plan.copy(),
             prunes=driver.plans.prunes,
             final_distance=np.linalg.norm(final_xy - goal_xy, axis=1))
  if record:
    out.update(xy=np.stack(trace_xy, 1), waypoint=np.stack(trace_waypoint, 1),
               node=np.stack(trace_node, 1), goal_xy=goal_xy)
  return out


def evaluate_tasks(make_env, agent: Agent, episodes_per_task: int,
                   seed: int, mode: str, patience: int = 50,
                   progress: str = "", traces: dict | None = None) -> dict:
  """OGBench's 5 tasks x `episodes_per_task`, all in one lockstep batch.
  A `traces` dict is filled with `run_episodes`' recorded arrays (episode
  order: task-major), for figures."""
  options = [dict(task_id=task) for task in range(1, NUM_TASKS + 1)
             for _ in range(episodes_per_task)]
  out = run_episodes(make_env, agent, options, seed, mode, patience,
                     progress=progress, record=traces is not None)
  if traces is not None:
    traces.update(out)
  success = out["success"].reshape(NUM_TASKS, episodes_per_task)
  total = int(success.sum())
  n = success.size
  return dict(
      success_rate=float(success.mean()),
      per_task=[float(x) for x in success.mean(1)],
      episodes_per_task=episodes_per_task,
      success_ci95=list(planning.wilson_interval(total, n)),
      planner_fraction=float(out["planned"].mean()),
      pruned_fraction=float((out["prunes"] > 0).mean()),
      mean_steps=float(out["steps"].mean()))


def validation_options(env, episodes: int, seed: int,
                       visited_xy: np.ndarray | None = None,
                       min_fraction: float = 0.5) -> list[dict]:
  """(start, goal) cell pairs for tuning, never one of the env's 5 tasks.

  Pairs are drawn uniformly (seeded) among the cells that `visited_xy`
  (float [T, >=2]; OGBench's `-val.npz` observations) visits, or among all
  free cells when it is None, whose maze-step distance is at least
  `min_fraction` of the largest one among those cells (and at least 4):
  the 5 tasks are long trips across the maze, and validation goals as long
  as theirs are what tells settings apart.
  """
  from data_gen import ogbench_maze  # pylint: disable=import-outside-toplevel
  u = env.unwrapped
  free, _ = ogbench_maze.cells(u.maze_map)
  pool = free
  if visited_xy is not None:
    seen = {u.xy_to_ij(xy) for xy in np.asarray(visited_xy)[:, :2]}
    pool = [c for c in free if c in seen]
  if len(pool) < 2:
    raise ValueError(f"validation goals: only {len(pool)} free cells visited")
  steps = {g: ogbench_maze.bfs_steps(u.maze_map, g) for g in pool}
  diameter = max(int(steps[g][a]) for g in pool for a in pool)
  min_steps = max(4, int(np.ceil(min_fraction * diameter)))
  tasks = {(tuple(ti["init_ij"]), tuple(ti["goal_ij"])) for ti in
           u.task_infos}
  pairs = [(a, g) for a in pool for g in pool
           if steps[g][a] >= min_steps and (a, g) not in tasks]
  if not pairs:
    raise ValueError(f"validation goals: no cell pair is {min_steps} steps "
                     "apart")
  rng = np.random.default_rng(seed)
  picks = rng.choice(len(pairs), episodes, replace=episodes > len(pairs))
  return [dict(task_info=dict(init_ij=pairs[i][0], goal_ij=pairs[i][1]))
          for i in picks]


def evaluate_validation(make_env, agent: Agent, episodes: int, seed: int,
                        mode: str, patience: int = 50,
                        visited_xy: np.ndarray | None = None,
                        min_fraction: float = 0.5,
                        progress: str = "") -> dict:
  """`episodes` validation episodes (`validation_options`) in one batch."""
  envs = [make_env() for _ in range(episodes)]
  options = validation_options(envs[0], episodes, seed, visited_xy,
                               min_fraction)
  out = run_episodes(make_env, agent, options, seed, mode, patience,
                     envs=envs, progress=progress)
  total = int(out["success"].sum())
  return dict(success_rate=float(out["success"].mean()), episodes=episodes,
              success_ci95=list(planning.wilson_interval(total, episodes)),
              planner_fraction=float(out["planned"].mean()),
              pruned_fraction=float((out["prunes"] > 0).mean()),
              goals="val_file" if visited_xy is not None else "free_cells",
              min_fraction=min_fraction, seed=seed)


def diagnose_failures(make_env, agent: Agent, episodes: int, seed: int,
                      mode: str, visited_xy: np.ndarray | None = None,
                      min_fraction: float = 0.5) -> dict:
  """Validation episodes, and for each failed one where it ended and why.

  Reads the simulator's ground truth (xy, cells) to explain failures: for
  choosing and debugging settings on validation goals, never training.
  Per failure: start and goal cells, the cell it ended in, the cell of
  the node it last localised on, and the Phi ranks (among all nodes) of
  the 8 nodes nearest the final position in observation space (the
  localisation prefilter keeps the first `agent.prefilter` of that order;
  PointMaze's observation is its xy position).
  """
  envs = [make_env() for _ in range(episodes)]
  u = envs[0].unwrapped
  options = validation_options(envs[0], episodes, seed, visited_xy,
                               min_fraction)
  out = run_episodes(make_env, agent, options, seed, mode, envs=envs,
                     record=True)
  node_obs = np.asarray(agent.node_obs)
  node_emb = np.asarray(agent.node_emb)
  failures = []
  for i in np.nonzero(~out["success"])[0]:
    n = int(out["steps"][i])
    final = out["xy"][i, n - 1]
    node = int(out["node"][i, n - 1])
    obs_emb = np.asarray(agent.phi_net.bind(agent.phi_params)(
        jnp.asarray(final[None], jnp.float32)))
    phi_rank = np.argsort(np.argsort(
        np.linalg.norm(node_emb - obs_emb, axis=1)))
    nearest = np.argsort(np.linalg.norm(node_obs[:, :2] - final, axis=1))[:8]
    failures.append(dict(
        episode=int(i), start=list(options[i]["task_info"]["init_ij"]),
        goal=list(options[i]["task_info"]["goal_ij"]),
        end_cell=list(u.xy_to_ij(final)),
        localised_cell=list(u.xy_to_ij(node_obs[node][:2])),
        prunes=int(out["prunes"][i]),
        nearest_phi_ranks=[int(phi_rank[j]) for j in nearest]))
  return dict(success_rate=float(out["success"].mean()), episodes=episodes,
              seed=seed, prefilter=agent.prefilter, failures=failures)
