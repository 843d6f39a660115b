"""`closed-loop-v1`: the agent executes its plans in the navigation env.

clean-v1 scores greedy walks on the learned graph between dataset frames.
Here the same agent as on OGBench (p2v_jax/agent.py: localise on the
graph, plan a waypoint, an inverse-dynamics controller turns it into an
action) acts in the MuJoCo navigation scene (data_gen/nav_env.py) from
starts and to goals drawn uniformly in free space with their own seed, so
neither is a dataset frame. An episode succeeds when the true position is
within `eval.success_radius` of the goal within `eval.closed_loop_steps`
env steps. The controller is fitted to the dataset's `actions` (the only
use of actions); its continuous output is executed as the env's discrete
action nearest to it in direction.

Image input: the env renders every agent's frame (and the goal's frame
once per episode) with the dataset's renderer, and the agent sees the
local metric's conv features of those frames, the same features Phi reads
(`models.phi_inputs`); graph nodes, waypoints and the controller's inputs
are those features too, and the metric scores them without re-encoding
(`local_metric.EncodedMetric`). Positions never reach the agent.

Ground truth (the env's positions) scores episodes and nothing else.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from p2v_jax import agent as agent_lib
from p2v_jax import files
from p2v_jax import heads
from p2v_jax import controller as controller_lib
from p2v_jax import local_metric as lm_lib
from p2v_jax import models
from p2v_jax import planning
from p2v_jax import plan2vec as p2v_lib
from p2v_jax.data.dataset import DataError, TrajectoryDataset
from p2v_jax.metric_writer import MetricWriter

PROTOCOL = "closed-loop-v1"


def nearest_actions(actions: np.ndarray, action_set: np.ndarray,
                    rank: np.ndarray | None = None) -> np.ndarray:
  """int [B]: for each continuous action [B, A], the row of `action_set`
  [K, A] with the largest cosine to it (ties: the first); with `rank` int
  [B], the rank[b]-th largest instead (0: the nearest; taken mod K)."""
  a = np.asarray(actions, np.float64)
  s = np.asarray(action_set, np.float64)
  cos = (a @ s.T) / (np.linalg.norm(a, axis=1, keepdims=True) + 1e-9) \
      / np.linalg.norm(s, axis=1)[None]
  if rank is None:
    return np.argmax(cos, axis=1)
  order = np.argsort(-cos, axis=1, kind="stable")
  rank = np.asarray(rank) % len(s)
  return order[np.arange(len(a)), rank]


class StallBreaker:
  """Which nearest discrete action each episode takes: the nearest in
  direction, unless its last step left the observation unchanged (the
  agent pushed into a wall or a corner; the same observation would get
  the same action forever), then the next nearest, one more for every
  further step that changes nothing. With `cycles`, the rank is instead
  how often the episode saw this observation before: an agent stepping
  to and fro between places (each one's action undoing another's) tries
  the next nearest action at every return, so a loop of any length is
  left once an action out of it is tried (a stall is a return too).
  Reads observations only."""

  def __init__(self, action_set: np.ndarray, num_envs: int,
               cycles: bool = False):
    self.action_set = action_set
    self.cycles = cycles
    self.stalled = np.zeros(num_envs, np.int64)
    self._seen = [dict() for _ in range(num_envs)]  # obs bytes -> visits

  def choose(self, actions: np.ndarray) -> np.ndarray:
    return nearest_actions(actions, self.action_set, self.stalled)

  def observe(self, before: np.ndarray, after: np.ndarray) -> None:
    """obs [B, D] before and after a step."""
    before = np.asarray(before, np.float64)
    after = np.asarray(after, np.float64)
    if not self.cycles:
      same = np.all(np.abs(after - before) <= 1e-7, axis=1)
      self.stalled = np.where(same, self.stalled + 1, 0)
      return
    for i, seen in enumerate(self._seen):
      if not seen:
        seen[before[i].tobytes()] = 1
      key = after[i].tobytes()
      self.stalled[i] = seen.get(key, 0)
      seen[key] = self.stalled[i] + 1


def train_controller(config, ds: TrajectoryDataset, inputs: np.ndarray,
                     workdir: str, writer: MetricWriter | None
                     ) -> controller_lib.Controller:
  """The inverse-dynamics controller on what the agent observes: `inputs`
  [N, F] (the states, or the images' conv features), with ds.actions."""
  if ds.actions is None:
    raise DataError("closed-loop evaluation needs the dataset's 'actions' "
                    "(datasets written before they were recorded lack "
                    "them: generate it again)")
  c = config.controller
  return controller_lib.train(
      inputs, ds.actions, ds.traj_id, hidden=tuple(c.hidden),
      max_offset=c.max_offset, steps=c.steps, batch_size=c.batch_size,
      learning_rate=c.learning_rate, seed=config.seed + 11,
      workdir=workdir, writer=writer, quiet=config.quiet)


def build_agent(config, metric, lm_params, net, params, inputs, graph,
                control: controller_lib.Controller) -> agent_lib.Agent:
  """The closed-loop agent over the graph's nodes; for images its
  observations are conv features (`inputs`), scored by the metric as
  such."""
  node_obs = jnp.asarray(inputs)
  a = config.agent
  if config.obs == "image":
    metric = lm_lib.EncodedMetric(metric)
  return agent_lib.Agent(
      metric=metric, lm_params=lm_params, phi_net=net, phi_params=params,
      controller_net=control.net, controller_params=control.params,
      graph=graph, node_obs=node_obs,
      node_emb=p2v_lib.embed_nodes(net, params, node_obs),
      node_ok=jnp.asarray(agent_lib.largest_component(graph)),
      prefilter=a.prefilter, lookahead=a.lookahead, full_speed=True,
      margin=a.margin, commit_to_goal=a.commit_to_goal,
      hold_steps=a.hold_steps, reach_score=a.reach_score,
      waypoint_score=a.waypoint_score, prune_after=a.prune_after,
      stay_margin=a.stay_margin, planner=a.get("planner", "greedy"),
      planner_depth=a.get("planner_depth", 2),
      distance=heads.from_config(config.plan2vec))


@functools.partial(jax.jit, static_argnames=("metric",))
def _within_reach(metric, lm_params, obs, goal_obs, reach_score):
  """bool [B]: the metric scores obs [B, D] within reach of goal_obs."""
  return metric.scores(lm_params, obs, goal_obs) <= reach_score


def _drive(env, agent: agent_lib.Agent, obs: np.ndarray,
           goal_obs: np.ndarray, active: np.ndarray, max_steps: int,
           action_set: np.ndarray, break_stalls: bool, finished,
           steps: np.ndarray | None = None,
           break_cycles: bool = False,
           follow_plans: bool = True) -> agent_lib.EpisodeDriver:
  """The per-step loop both closed-loop runs share: act, step the env,
  (optionally) break stalls, end the episodes `finished(obs, active)`
  says are over (bool [B]). Counts env steps into `steps`; returns the
  driver (its plans hold what each episode pruned)."""
  driver = agent_lib.EpisodeDriver(agent, goal_obs,
                                   np.full(len(obs), follow_plans))
  breaker = StallBreaker(action_set, len(obs), cycles=break_cycles)
  active = active.copy()
  for _ in range(max_steps):
    if not active.any():
      break
    out = driver.step(obs, active)
    before = obs
    obs = env.step(breaker.choose(out["action"]), active)
    if break_stalls:
      breaker.observe(before, obs)
    if steps is not None:
      steps += active
    active &= ~finished(obs, active)
  return driver


def run_episodes(env, agent: agent_lib.Agent, starts: np.ndarray,
                 goals: np.ndarray, max_steps: int,
                 action_set: np.ndarray, break_stalls: bool = False,
                 break_cycles: bool = False,
                 mode: str = "plan") -> dict[str, np.ndarray]:
  """Lockstep episodes in a batched NavEnv (B = env.num_envs).

  Args:
    env: data_gen.nav_env.NavEnv (or ImageNavEnv) with B agents.
    starts, goals: float [B, 2] positions (ground truth, placed by the env).
    action_set: float [K, 2] the env's discrete actions.
    break_stalls: discrete actions through `StallBreaker` (else always the
      nearest in direction); break_cycles: with break_stalls, rank by
      earlier visits of the observation (`StallBreaker` cycles).
    mode: "plan" (follow least-cost paths on the learned graph) or
      "greedy" (each hop by `agent.planner` on Phi: greedy, lookahead or
      subgoal).

  Returns:
    success bool [B], steps int [B] (env steps taken).
  """
  if mode not in ("plan", "greedy"):
    raise ValueError(f"agent.mode must be 'plan' or 'greedy', got {mode!r}")
  obs, goal_obs = env.reset(starts, goals)
  success = env.success(obs, goal_obs)
  steps = np.zeros(len(obs), np.int64)

  def finished(obs, active):
    reached = env.success(obs, goal_obs) & active
    success[:] |= reached
    return reached

  _drive(env, agent, obs, goal_obs, ~success, max_steps, action_set,
         break_stalls, finished, steps, break_cycles, mode == "plan")
  return dict(success=success, steps=steps)


def practice(env, agent: agent_lib.Agent, starts: np.ndarray,
             goals: np.ndarray, max_steps: int, action_set: np.ndarray,
             prune_after: int, break_stalls: bool = False,
             break_cycles: bool = False) -> list[tuple[int, int]]:
  """Practice episodes that find edges the agent cannot execute.

  Each episode drops, for itself, the edges it is stuck on (its
  cost-to-go on the graph sets no new low for `prune_after` steps:
  `agent.EpisodePlans`); the union over episodes is returned, for the
  evaluation agent's graph. The agent decides alone when an episode is
  over: when the local metric scores its observation within
  `agent.reach_score` of the goal observation (the simulator's success
  signal is not read). B = env.num_envs episodes.

  Returns:
    [(src, dst)] directed edges, sorted, without repeats.
  """
  trial = dataclasses.replace(agent, prune_after=prune_after)
  obs, goal_obs = env.reset(starts, goals)
  arrived = lambda o: np.asarray(_within_reach(
      trial.metric, trial.lm_params, jnp.asarray(o), jnp.asarray(goal_obs),
      trial.reach_score))
  driver = _drive(env, trial, obs, goal_obs, ~arrived(obs), max_steps,
                  action_set, break_stalls, lambda o, _: arrived(o),
                  break_cycles=break_cycles)
  return sorted({e for edges in driver.plans.removed for e in edges})


def with_practice(config, agent: agent_lib.Agent, make_env,
                  action_set: np.ndarray
                  ) -> tuple[agent_lib.Agent, dict[str, int]]:
  """The agent after `config.agent.practice_episodes` practice episodes
  (`practice`; starts and goals from `eval.closed_loop_seed` +
  `agent.practice_seed_offset`): its graph without the edges practice
  found it cannot execute, localising on that graph's largest component.
  `make_env(n)` builds an n-agent env. Returns (agent, summary)."""
  a, e = config.agent, config.eval
  n = a.practice_episodes
  env, pos_env = make_env(n)
  try:
    rng = np.random.default_rng(e.closed_loop_seed + a.practice_seed_offset)
    starts, goals = pos_env.sample_free(n, rng), pos_env.sample_free(n, rng)
    edges = practice(env, agent, starts, goals, e.closed_loop_steps,
                     action_set, a.practice_prune_after,
                     break_stalls=a.get("break_stalls", False),
                     break_cycles=a.get("break_cycles", False))
  finally:
    if hasattr(env, "close"):
      env.close()
  graph = agent_lib.without_edges(agent.graph, edges)
  ok = agent_lib.largest_component(graph)
  return (dataclasses.replace(agent, graph=graph, node_ok=jnp.asarray(ok)),
          {"practice_episodes": int(n), "pruned_edges": len(edges),
           "nodes_kept": int(ok.sum())})


def evaluate(config, ds: TrajectoryDataset, metric, lm_params, net, params,
             inputs: np.ndarray, graph, workdir: str,
             writer: MetricWriter | None = None) -> dict[str, Any]:
  """results.json's `closed_loop` for a navigation run (state or image).

  Returns:
    {"protocol", "obs", "success_rate", "episodes", "success_ci95",
     "mean_steps", "max_steps", "seed"}.
  """
  # pylint: disable-next=import-outside-toplevel
  from data_gen import nav_env, navigation
  e = config.eval
  control = train_controller(config, ds, inputs, workdir, writer)
  agent = build_agent(config, metric, lm_params, net, params, inputs, graph,
                      control)
  layout = ds.meta.get("layout", config.layout)
  n = e.closed_loop_episodes

  def make_env(count):
    """(env the agent acts in, its position env)."""
    if config.obs == "image":
      env = nav_env.ImageNavEnv(
          layout, count, seed=e.closed_loop_seed,
          featurize=lambda frames: models.phi_inputs(config, metric,
                                                     lm_params, frames),
          image_size=int(ds.obs.shape[1]), success_radius=e.success_radius)
      return env, env.env
    env = nav_env.NavEnv(layout, count, seed=e.closed_loop_seed,
                         success_radius=e.success_radius)
    return env, env

  summary = {}
  if config.agent.get("practice_episodes", 0) > 0:
    agent, summary = with_practice(config, agent, make_env,
                                   navigation.ACTION_SET)
  env, pos_env = make_env(n)
  rng = np.random.default_rng(e.closed_loop_seed)
  starts = pos_env.sample_free(n, rng)
  goals = pos_env.sample_free(n, rng)
  try:
    out = run_episodes(env, agent, starts, goals, e.closed_loop_steps,
                       navigation.ACTION_SET,
                       break_stalls=config.agent.get("break_stalls", False),
                       break_cycles=config.agent.get("break_cycles", False),
                       mode=config.agent.get("mode", "plan"))
  finally:
    if config.obs == "image":
      env.close()
  total = int(out["success"].sum())
  return dict(protocol=PROTOCOL, obs=config.obs, success_rate=total / n,
              episodes=n, mode=config.agent.get("mode", "plan"),
              planner=config.agent.get("planner", "greedy"),
              success_ci95=list(planning.wilson_interval(total, n)),
              mean_steps=float(out["steps"].mean()), **summary,
              max_steps=int(e.closed_loop_steps),
              seed=int(e.closed_loop_seed))


# settings closed-loop-v1 reads that leave the trained stages unchanged,
# and the mesh size (a run resumes, or is re-evaluated, on other devices)
TEST_TIME = ("agent", "controller", "quiet", "figures",
             "eval.closed_loop_episodes", "eval.closed_loop_steps",
             "eval.closed_loop_seed", "devices")


def evaluate_workdir(config, workdir: str,
                     update_results: bool = False) -> dict[str, Any]:
  """closed-loop-v1 for a finished navigation run, with `config`'s agent,
  controller and closed-loop settings (which may differ from the run's):
  restores the trained stages (pipeline.load_trained), fits or restores
  the controller, writes WORKDIR/closed_loop.json and returns it.

  With `update_results`, WORKDIR/results.json's `closed_loop` becomes this
  evaluation (its own commit and test-time settings under
  `closed_loop.evaluated`; the rest of results.json is untouched), so
  tables built from results.json read it."""
  # pylint: disable-next=import-outside-toplevel
  from p2v_jax import pipeline
  if update_results:
    with open(os.path.join(workdir, "config.json")) as f:
      reported = json.load(f)["eval"].get("closed_loop_seed")
    if config.eval.closed_loop_seed != reported:
      raise ValueError(
          f"{workdir}: closed_loop_seed {config.eval.closed_loop_seed} is "
          f"not the run's reported seed {reported} (a validation seed): "
          "results.json is left as it is")
  run = pipeline.load_trained(config, workdir, ignore=TEST_TIME)
  result = evaluate(config, run.dataset, run.metric, run.lm_params, run.net,
                    run.params, run.inputs, run.graph, workdir)
  result.update(agent=config.agent.to_dict(), **files.provenance(config))
  files.write_text(os.path.join(workdir, "closed_loop.json"),
                   json.dumps(result, indent=2, sort_keys=True))
  if update_results:
    path = os.path.join(workdir, "results.json")
    with open(path) as f:
      results = json.load(f)
    entry = {k: v for k, v in result.items()
             if k not in ("agent", "config", "versions")}
    entry["evaluated"] = {
        "commit": result.get("commit"), "dirty": result.get("dirty"),
        **{k: result["config"][k] for k in ("agent", "controller")}}
    results["closed_loop"] = entry
    files.write_text(path, json.dumps(results, indent=2, sort_keys=True))
  return result
