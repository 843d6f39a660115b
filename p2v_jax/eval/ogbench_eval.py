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
pairs, drawn with their own seed among free cells, never the 5 tasks.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence

import jax.numpy as jnp
import numpy as np

from p2v_jax import planning
from p2v_jax.agent import Agent

NUM_TASKS = 5


def run_episodes(make_env: Callable[[], object], agent: Agent,
                 options: Sequence[dict], seed: int, mode: str,
                 patience: int = 50, envs: list | None = None,
                 progress: str = "") -> dict[str, np.ndarray]:
  """Runs one episode per entry of `options` (passed to env.reset).

  Args:
    make_env: builds one OGBench env (TimeLimit-wrapped, as OGBench's).
    agent: the agent; mode: one of agent.MODES.
    seed: seeds numpy's global RNG (the env draws its start/goal noise
      from it) and each env's own.

  Returns:
    success bool [B], steps int [B], planned bool [B] (switched to the
    planner), final_distance float [B] (ground truth, for reports).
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
  goal_nodes = agent.localise(goals)
  tables = jnp.asarray(agent.plan_tables(goal_nodes))
  cost_to_go = (jnp.asarray(agent.plan_costs(goal_nodes)) if agent.margin > 0
                else None)
  use_plan = np.full(b, mode == "plan")
  best = np.full(b, np.inf)
  since_best = np.zeros(b, np.int64)
  active = np.ones(b, bool)
  homing = np.zeros(b, bool)
  held_waypoint = np.zeros_like(obs)
  held_for = np.full(b, 1 << 30)  # no waypoint held yet
  success = np.zeros(b, bool)
  steps = np.zeros(b, np.int64)
  final_xy = np.zeros((b, 2))
  start = time.perf_counter()
  t = 0
  while active.any():
    held = ((held_waypoint, held_for < agent.hold_steps)
            if agent.hold_steps > 0 else None)
    out = agent.act(obs, goals, goal_nodes, tables, use_plan, cost_to_go,
                    homing if agent.commit_to_goal else None, held)
    homing |= out["reached"]
    held_waypoint = out["waypoint"]
    held_for = np.where(out["renewed"], 1, held_for + 1)
    if mode == "greedy_then_plan":
      improved = out["phi_to_goal"] < best - 1e-6
      best = np.where(improved, out["phi_to_goal"], best)
      since_best = np.where(improved, 0, since_best + 1)
      use_plan |= since_best >= patience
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
  return dict(success=success, steps=steps, planned=use_plan.copy(),
              final_distance=np.linalg.norm(final_xy - goal_xy, axis=1))


def evaluate_tasks(make_env, agent: Agent, episodes_per_task: int,
                   seed: int, mode: str, patience: int = 50,
                   progress: str = "") -> dict:
  """OGBench's 5 tasks x `episodes_per_task`, all in one lockstep batch."""
  options = [dict(task_id=task) for task in range(1, NUM_TASKS + 1)
             for _ in range(episodes_per_task)]
  out = run_episodes(make_env, agent, options, seed, mode, patience,
                     progress=progress)
  success = out["success"].reshape(NUM_TASKS, episodes_per_task)
  total = int(success.sum())
  n = success.size
  return dict(
      success_rate=float(success.mean()),
      per_task=[float(x) for x in success.mean(1)],
      episodes_per_task=episodes_per_task,
      success_ci95=list(planning.wilson_interval(total, n)),
      planner_fraction=float(out["planned"].mean()),
      mean_steps=float(out["steps"].mean()))


def validation_options(env, episodes: int, seed: int) -> list[dict]:
  """(start, goal) cell pairs for tuning: free cells, at least 4 apart in
  maze steps, never one of the env's evaluation tasks."""
  from data_gen import ogbench_maze  # pylint: disable=import-outside-toplevel
  u = env.unwrapped
  free, _ = ogbench_maze.cells(u.maze_map)
  tasks = {(tuple(ti["init_ij"]), tuple(ti["goal_ij"])) for ti in
           u.task_infos}
  rng = np.random.default_rng(seed)
  options = []
  while len(options) < episodes:
    a, g = (free[i] for i in rng.choice(len(free), 2, replace=False))
    bfs = ogbench_maze.bfs_steps(u.maze_map, g)
    if (a, g) in tasks or bfs[a] < 4:
      continue
    options.append(dict(task_info=dict(init_ij=a, goal_ij=g)))
  return options


def evaluate_validation(make_env, agent: Agent, episodes: int, seed: int,
                        mode: str, patience: int = 50,
                        progress: str = "") -> dict:
  env = make_env()
  options = validation_options(env, episodes, seed)
  out = run_episodes(make_env, agent, options, seed, mode, patience,
                     progress=progress)
  total = int(out["success"].sum())
  return dict(success_rate=float(out["success"].mean()), episodes=episodes,
              success_ci95=list(planning.wilson_interval(total, episodes)),
              planner_fraction=float(out["planned"].mean()),
              seed=seed)
