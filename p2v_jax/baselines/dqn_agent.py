"""Goal-conditioned DQN with hindsight relabelling: the Fig. 6 (centre)
sample-efficiency baseline.

Q(s, g) is an MLP over the concatenated observation and goal with one output
per discrete action. The reward is the *learned* local metric, as in the
paper: a jax-traceable callable `reached(obs [B, D], goal [B, D]) -> bool
[B]` (in the experiments: local-metric score f(s', g) <= 1). Every step
costs -1 and an episode terminates when `reached(s', g)`; the environment's
own success signal (true distance) is used only by `evaluate_dqn`.

One transition's TD error (rlax naming: tm1 = before, t = after):

    target = r_t + discount_t * max_a Q_target(s_t, g)
    discount_t = gamma * (1 - reached(s_t, g)),   r_t = -1

batched with vmap, Huber loss, target under stop_gradient. The target
network is a separate params pytree, soft-updated every step. The replay
buffer keeps whole episodes in fixed-size arrays (a ring over episodes);
sampling draws transitions uniformly and, with probability `her_fraction`,
replaces the goal by a state its own episode reaches later ("future"
strategy), recomputing termination with `reached`.

The environment is passed in (this module never imports mujoco); it needs
`num_envs`, `num_actions`, `reset(rng=None) -> (obs [B, D], goal [B, D])`,
`step(actions [B], active [B]) -> obs [B, D]` and `success(obs, goal) ->
bool [B]` (data_gen.nav_env.NavEnv has them).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import functools
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import nnx, struct

from p2v_jax import nets
from p2v_jax import training
from p2v_jax.metric_writer import MetricWriter

Reached = Callable[[jax.Array, jax.Array], jax.Array]


class QNetwork(nnx.Module):
  """Q(s, g): [B, D] x [B, D] -> [B, A]; inputs normalised by fixed stats."""

  def __init__(self, obs_dim: int, num_actions: int, mean: np.ndarray,
               std: np.ndarray, *, hidden: Sequence[int] = (256, 256),
               fourier_octaves: int = 0, rngs: nnx.Rngs):
    self.normalize = nets.Normalizer(mean, std)
    self.fourier_octaves = fourier_octaves
    width = 2 * obs_dim * (1 + 2 * fourier_octaves)
    self.mlp = nets.MLP([width, *hidden, num_actions], rngs=rngs)

  def __call__(self, obs: jax.Array, goal: jax.Array) -> jax.Array:
    x = jnp.concatenate([self.normalize(obs), self.normalize(goal)], -1)
    return self.mlp(nets.fourier_features(x, self.fourier_octaves))


@struct.dataclass
class QFunction:
  """A trained Q network: its static structure and its parameters."""

  net: nets.Network = struct.field(pytree_node=False)
  params: nnx.State

  def __call__(self, obs: jax.Array, goal: jax.Array) -> jax.Array:
    return self.net.bind(self.params)(obs, goal)


# ---------------------------------------------------------------------------
# Per-transition math (vmapped at the call site).


def td_target(r_t: jax.Array, discount_t: jax.Array,
              q_t: jax.Array) -> jax.Array:
  """r_t + discount_t * max_a q_t[a], under stop_gradient.

  Args:
    r_t: [] reward of the transition.
    discount_t: [] gamma, or 0 where s_t is terminal.
    q_t: [A] target-network values of s_t.
  """
  if r_t.ndim != 0 or discount_t.ndim != 0 or q_t.ndim != 1:
    raise ValueError(f"td_target expects ranks [], [], [A]; got "
                     f"{r_t.shape}, {discount_t.shape}, {q_t.shape}")
  return jax.lax.stop_gradient(r_t + discount_t * jnp.max(q_t))


def q_learning_error(q_tm1: jax.Array, a_tm1: jax.Array, r_t: jax.Array,
                     discount_t: jax.Array, q_t: jax.Array) -> jax.Array:
  """target - q_tm1[a_tm1] for one transition (gradient through q_tm1).

  Args:
    q_tm1: [A] online values of s_tm1; a_tm1: [] int action taken.
    r_t, discount_t, q_t: as in `td_target`.
  """
  if q_tm1.ndim != 1 or a_tm1.ndim != 0:
    raise ValueError(f"q_learning_error expects ranks [A], []; got "
                     f"{q_tm1.shape}, {a_tm1.shape}")
  return td_target(r_t, discount_t, q_t) - q_tm1[a_tm1]


# ---------------------------------------------------------------------------
# Replay buffer of episodes.


@struct.dataclass
class ReplayBuffer:
  """A ring of E episodes of at most T steps.

  obs: float32 [E, T + 1, D] s_0 .. s_T (slots past `length` repeat the
    last state); action: int32 [E, T]; goal: float32 [E, D] the episode's
    commanded goal; length: int32 [E] transitions in the episode (0 = empty
    slot); insert: int32 [] next slot to write; size: int32 [] filled slots.
  """

  obs: jax.Array
  action: jax.Array
  goal: jax.Array
  length: jax.Array
  insert: jax.Array
  size: jax.Array

  @property
  def capacity(self) -> int:
    return self.obs.shape[0]

  @property
  def horizon(self) -> int:
    return self.action.shape[1]


def buffer_init(capacity: int, horizon: int, obs_dim: int) -> ReplayBuffer:
  """An empty buffer of `capacity` episodes of at most `horizon` steps."""
  return ReplayBuffer(
      obs=jnp.zeros((capacity, horizon + 1, obs_dim), jnp.float32),
      action=jnp.zeros((capacity, horizon), jnp.int32),
      goal=jnp.zeros((capacity, obs_dim), jnp.float32),
      length=jnp.zeros((capacity,), jnp.int32),
      insert=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32))


@jax.jit
def buffer_add(buffer: ReplayBuffer, obs: jax.Array, action: jax.Array,
               goal: jax.Array, length: jax.Array) -> ReplayBuffer:
  """Appends the non-empty ones of B episodes, overwriting the oldest.

  Episode i of the non-empty ones goes to slot (insert + i) % capacity.

  Args:
    obs: [B, T + 1, D]; action: [B, T]; goal: [B, D]; length: [B] (episodes
      with length 0 are skipped).
  """
  keep = length > 0
  rank = jnp.cumsum(keep) - 1
  added = jnp.sum(keep).astype(jnp.int32)
  # With more new episodes than slots only the last `capacity` are written
  # (a scatter with repeated indices would pick one arbitrarily).
  keep &= rank >= added - buffer.capacity
  slot = jnp.where(keep, (buffer.insert + rank) % buffer.capacity,
                   buffer.capacity)  # out of range: dropped
  return buffer.replace(
      obs=buffer.obs.at[slot].set(obs, mode="drop"),
      action=buffer.action.at[slot].set(action, mode="drop"),
      goal=buffer.goal.at[slot].set(goal, mode="drop"),
      length=buffer.length.at[slot].set(length, mode="drop"),
      insert=(buffer.insert + added) % buffer.capacity,
      size=jnp.minimum(buffer.size + added, buffer.capacity))


@struct.dataclass
class Batch:
  """Sampled transitions [B]; episode, t, goal_t say where they came from
  (goal_t = -1: the commanded goal, else the relabelled goal is
  obs[episode, goal_t])."""

  obs: jax.Array
  action: jax.Array
  next_obs: jax.Array
  goal: jax.Array
  episode: jax.Array
  t: jax.Array
  goal_t: jax.Array


def future_index(u: jax.Array, t: jax.Array, length: jax.Array) -> jax.Array:
  """A uniform step in t + 1 .. length from u in [0, 1) (one transition)."""
  span = jnp.maximum(length - t, 1)
  return jnp.minimum(t + 1 + jnp.floor(u * span).astype(jnp.int32), length)


def sample_batch(key: jax.Array, buffer: ReplayBuffer, batch_size: int,
                 her_fraction: float) -> Batch:
  """Uniform transitions with "future" hindsight goals (needs size > 0)."""
  k_index, k_her, k_future = jax.random.split(key, 3)
  # Number the stored transitions 0 .. total - 1, episode by episode, and
  # draw numbers uniformly (an inverse CDF: far cheaper on CPU than
  # jax.random.categorical over the episodes).
  ends = jnp.cumsum(buffer.length)  # [E]
  index = jax.random.randint(k_index, (batch_size,), 0, ends[-1])
  episode = jnp.searchsorted(ends, index, side="right").astype(jnp.int32)
  length = buffer.length[episode]
  t = index - (ends[episode] - length)
  future = jax.vmap(future_index)(
      jax.random.uniform(k_future, (batch_size,)), t, length)
  her = jax.random.uniform(k_her, (batch_size,)) < her_fraction
  goal = jnp.where(her[:, None], buffer.obs[episode, future],
                   buffer.goal[episode])
  return Batch(obs=buffer.obs[episode, t], action=buffer.action[episode, t],
               next_obs=buffer.obs[episode, t + 1], goal=goal,
               episode=episode, t=t, goal_t=jnp.where(her, future, -1))


# ---------------------------------------------------------------------------
# The jitted update (state: a training.TrainState with a target network).


def make_update_chunk(net: nets.Network,
                      optimizer: optax.GradientTransformation,
                      reached: Reached, *, batch_size: int, gamma: float,
                      her_fraction: float, target_tau: float,
                      huber_delta: float, updates_per_call: int, seed: int):
  """Returns jitted `chunk(state, buffer) -> (state, metrics)` (donated).

  A call runs `updates_per_call` gradient steps; step k's batch comes from
  `fold_in(key(seed), k)`, so results do not depend on how steps are
  grouped into calls.
  """
  base_key = jax.random.key(seed)
  example_error = jax.vmap(q_learning_error)

  def loss_fn(params, target_params, batch: Batch):
    done = reached(batch.next_obs, batch.goal)
    reward = -jnp.ones((batch_size,), jnp.float32)
    discount = gamma * (1.0 - done.astype(jnp.float32))
    q_tm1 = net.bind(params)(batch.obs, batch.goal)
    q_t = net.bind(target_params)(batch.next_obs, batch.goal)
    error = example_error(q_tm1, batch.action, reward, discount, q_t)
    loss = jnp.mean(optax.huber_loss(error, delta=huber_delta))
    return loss, (q_tm1, done)

  def one_step(state: training.TrainState, buffer: ReplayBuffer):
    key = jax.random.fold_in(base_key, state.step)
    batch = sample_batch(key, buffer, batch_size, her_fraction)
    (loss, (q, done)), grads = jax.value_and_grad(loss_fn, has_aux=True)(
        state.params, state.target_params, batch)
    updates, opt_state = optimizer.update(grads, state.opt_state,
                                          state.params)
    params = optax.apply_updates(state.params, updates)
    target_params = optax.incremental_update(params, state.target_params,
                                             target_tau)
    state = state.replace(params=params, target_params=target_params,
                          opt_state=opt_state, step=state.step + 1)
    return state, {"dqn/loss": loss, "dqn/mean_q": jnp.mean(q),
                   "dqn/reached_fraction": jnp.mean(done)}

  def chunk(state: training.TrainState, buffer: ReplayBuffer):
    state, metrics = jax.lax.scan(lambda s, _: one_step(s, buffer), state,
                                  None, length=updates_per_call)
    return state, jax.tree_util.tree_map(jnp.mean, metrics)

  return jax.jit(chunk, donate_argnums=0)


@functools.partial(jax.jit, static_argnums=(0, 1))
def epsilon_greedy(net: nets.Network, num_actions: int, params, obs, goal,
                   key, epsilon):
  """Epsilon-greedy actions int32 [B] for obs, goal [B, D]; compiled once
  per (network, action count), for training and evaluation alike."""
  greedy = jnp.argmax(net.bind(params)(obs, goal), axis=-1)
  k_eps, k_rand = jax.random.split(key)
  rand = jax.random.randint(k_rand, greedy.shape, 0, num_actions)
  explore = jax.random.uniform(k_eps, greedy.shape) < epsilon
  return jnp.where(explore, rand, greedy).astype(jnp.int32)


def make_act(net: nets.Network, num_actions: int):
  """`act(params, obs, goal, key, epsilon) -> [B]` (see epsilon_greedy)."""
  return functools.partial(epsilon_greedy, net, num_actions)


# ---------------------------------------------------------------------------
# Collection + training loop, and evaluation.


@struct.dataclass
class Collection:
  """`train_dqn`'s loop state between rounds of episodes (host side).

  Attributes:
    train: the learner's state (with a target network).
    buffer: the replay buffer.
    env_steps: environment transitions collected so far.
    rounds: rounds of episodes run.
    episodes: non-empty episodes stored.
    owed: gradient steps owed for the collected transitions, not yet run.
    epsilon: the exploration rate of the last environment step.
    metrics: host floats of the last update chunk ({} before the first).
    empty_rounds: rounds in which every agent started at its goal.
    rows: the log so far, one dict per round.
  """

  train: training.TrainState
  buffer: ReplayBuffer
  env_steps: int = struct.field(pytree_node=False)
  rounds: int = struct.field(pytree_node=False)
  episodes: int = struct.field(pytree_node=False)
  owed: float = struct.field(pytree_node=False)
  epsilon: float = struct.field(pytree_node=False)
  metrics: dict[str, float] = struct.field(pytree_node=False)
  empty_rounds: int = struct.field(pytree_node=False)
  rows: tuple[dict[str, Any], ...] = struct.field(pytree_node=False)


def train_dqn(env, reached: Reached, *, env_steps: int, seed: int,
              horizon: int = 10, hidden: Sequence[int] = (256, 256),
              fourier_octaves: int = 0, learning_rate: float = 1e-3,
              gamma: float = 0.98, batch_size: int = 128,
              replay_size: int = 10_000, her_fraction: float = 0.8,
              target_tau: float = 0.05, huber_delta: float = 1.0,
              grad_clip: float = 1.0, updates_per_step: float = 1.0,
              updates_per_call: int = 50, eps_start: float = 1.0,
              eps_end: float = 0.1, eps_fraction: float = 0.5,
              quiet: bool = True, writer: MetricWriter | None = None
              ) -> tuple[QFunction, list[dict[str, Any]]]:
  """Collects exactly `env_steps` environment steps and learns Q from them.

  Episodes of at most `horizon` steps run `env.num_envs` at a time from
  `env.reset()`; an agent stops when `reached(s', g)` (the learned reward)
  or when the budget is spent. Epsilon decays linearly from `eps_start` to
  `eps_end` over the first `eps_fraction` of the budget. After each round of
  episodes the learner owes `updates_per_step` gradient steps per collected
  transition and runs them in jitted chunks of `updates_per_call` (a last
  remainder of fewer than `updates_per_call` is not run).

  The rounds are driven by `training.run_resumable`, one round per call,
  counted in environment steps; there is no checkpointing (the MuJoCo
  environment's state is not a pytree).

  Args:
    env: the environment (see the module docstring).
    reached: jax-traceable `(obs [B, D], goal [B, D]) -> bool [B]`.
    env_steps: the total number of environment transitions.
    seed: network init and all learner randomness (the env has its own).
    replay_size: buffer capacity in transitions (replay_size // horizon
      episodes).
    quiet: no progress lines on stderr.
    writer: where each round's row goes (stage 'dqn'); a non-finite loss
      raises FloatingPointError with or without one.

  Returns:
    (the learned QFunction, log rows: one dict per round of episodes).
  """
  if env_steps < 1:
    raise ValueError(f"env_steps must be >= 1, got {env_steps}")
  began = time.perf_counter()
  b = env.num_envs
  first_obs, first_goal = env.reset()
  obs_dim = first_obs.shape[1]
  reached_fn = jax.jit(reached)
  first = np.concatenate([first_obs, first_goal])
  net, params = nets.init_network(
      lambda rngs: QNetwork(obs_dim, env.num_actions, first.mean(0),
                            first.std(0), hidden=tuple(hidden),
                            fourier_octaves=fourier_octaves, rngs=rngs),
      seed)
  optimizer = optax.chain(optax.clip(grad_clip), optax.adam(learning_rate))
  chunk = make_update_chunk(
      net, optimizer, reached, batch_size=batch_size, gamma=gamma,
      her_fraction=her_fraction, target_tau=target_tau,
      huber_delta=huber_delta, updates_per_call=updates_per_call,
      seed=seed + 1)
  act = make_act(net, env.num_actions)
  act_key = jax.random.key(seed + 2)

  def run_round(loop: Collection) -> tuple[Collection, dict[str, Any]]:
    """One round of `b` episodes, then the gradient steps they owe."""
    obs, goal = env.reset() if loop.rounds else (first_obs, first_goal)
    steps, eps, state = loop.env_steps, loop.epsilon, loop.train
    ep_obs = np.repeat(obs[:, None], horizon + 1, axis=1)  # [B, T+1, D]
    ep_act = np.zeros((b, horizon), np.int32)
    length = np.zeros((b,), np.int32)
    active = ~np.asarray(reached_fn(obs, goal))
    reached_count = 0
    for k in range(horizon):
      room = env_steps - steps
      active &= np.cumsum(active) <= room  # the budget, lowest index first
      if not active.any():
        break
      progress = steps / max(eps_fraction * env_steps, 1e-9)
      eps = eps_start + (eps_end - eps_start) * min(progress, 1.0)
      actions = np.asarray(act(state.params, obs, goal,
                               jax.random.fold_in(act_key, steps), eps))
      nxt = env.step(actions, active)
      ep_act[:, k] = np.where(active, actions, 0)
      ep_obs[:, k + 1:] = np.where(active[:, None, None], nxt[:, None],
                                   ep_obs[:, k + 1:])
      length += active
      steps += int(active.sum())
      done = np.asarray(reached_fn(nxt, goal)) & active
      reached_count += int(done.sum())
      active &= ~done
      obs = nxt
    empty_rounds = loop.empty_rounds
    if not length.any():
      empty_rounds += 1  # every start already counted as reached
      if empty_rounds > 1000:
        raise RuntimeError("reached(s_0, g) held for every episode of 1000 "
                           "rounds of resets; check `reached`")
    buffer = buffer_add(loop.buffer, ep_obs, ep_act, goal, length)
    stored = int((length > 0).sum())
    owed = loop.owed + updates_per_step * int(length.sum())
    metrics = loop.metrics
    while owed >= updates_per_call:
      state, chunk_metrics = chunk(state, buffer)
      metrics = {k: float(v) for k, v in chunk_metrics.items()}
      owed -= updates_per_call
    row = {"env_steps": steps, "episodes": loop.episodes + stored,
           "updates": int(state.step), "epsilon": float(eps),
           "reached": reached_count / max(stored, 1),
           "seconds": time.perf_counter() - began, **metrics}
    return loop.replace(
        train=state, buffer=buffer, env_steps=steps, rounds=loop.rounds + 1,
        episodes=loop.episodes + stored, owed=owed, epsilon=eps,
        metrics=metrics, empty_rounds=empty_rounds,
        rows=loop.rows + (row,)), row

  start = Collection(
      train=training.init_state(params, optimizer, with_target=True),
      buffer=buffer_init(max(1, replay_size // horizon), horizon, obs_dim),
      env_steps=0, rounds=0, episodes=0, owed=0.0, epsilon=eps_start,
      metrics={}, empty_rounds=0, rows=())
  loop = training.run_resumable(
      stage="dqn", state=start, chunk_fn=run_round, total_steps=env_steps,
      steps_done=lambda loop: loop.env_steps, writer=writer, quiet=quiet)
  return QFunction(net=net, params=loop.train.params), list(loop.rows)


def evaluate_dqn(env, q: QFunction, episodes: int = 500, horizon: int = 50,
                 seed: int = 2024, starts: np.ndarray | None = None,
                 goals: np.ndarray | None = None) -> float:
  """Greedy (epsilon 0) success rate under the environment's success signal.

  Starts and goals are drawn from `np.random.default_rng(seed)`, or are the
  given `starts` / `goals` (float [E, 2], e.g. a pipeline run's test pairs;
  `episodes` is then E). An episode ends as soon as `env.success` holds;
  unfinished ones are failures.
  """
  if (starts is None) != (goals is None):
    raise ValueError("give both starts and goals, or neither")
  if starts is not None:
    starts, goals = np.asarray(starts), np.asarray(goals)
    if starts.ndim != 2 or starts.shape != goals.shape:
      raise ValueError(f"starts and goals must be [E, D] alike, got "
                       f"{starts.shape} and {goals.shape}")
    episodes = len(starts)
  act = make_act(q.net, env.num_actions)
  rng = np.random.default_rng(seed)
  key = jax.random.key(0)
  successes = 0
  for lo in range(0, episodes, env.num_envs):
    live = np.arange(env.num_envs) < episodes - lo
    if starts is None:
      obs, goal = env.reset(rng=rng)
    else:  # the last batch is padded with its first pair, not scored
      take = np.where(live, lo + np.arange(env.num_envs), lo)
      obs, goal = env.reset(starts=starts[take], goals=goals[take])
    done = env.success(obs, goal) & live
    for _ in range(horizon):
      active = live & ~done
      if not active.any():
        break
      actions = np.asarray(act(q.params, obs, goal, key, 0.0))
      obs = env.step(actions, active)
      done |= env.success(obs, goal) & active
    successes += int(done.sum())
  return successes / episodes
