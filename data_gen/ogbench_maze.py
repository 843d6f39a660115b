r"""OGBench PointMaze: datasets by OGBench's own recipe, and its simulator.

With data_gen.render and data_gen.navigation, the only code that imports
mujoco (through the `ogbench` package). Two jobs:

1. `generate`: a dataset in OGBench's file format, made offline by the
   recipe of OGBench's `data_gen_scripts/generate_locomaze.py` (reimplemented,
   not copied): the point is driven toward the env's oracle subgoal (the
   next maze cell on a BFS path to the current goal) with unit direction
   plus N(0, noise) action noise, clipped to [-1, 1].
     navigate: start anywhere, goals at random non-hallway cells; a new goal
               whenever one is reached (1 000 episodes x 1 001 steps; giant
               500 x 2 001);
     stitch:   start anywhere, one goal 4 cells away (5 000 x 201).
   Episodes num_episodes // 10 more go to `<name>-val.npz` beside. Keys
   (float32 unless noted): observations [T, 2], actions [T, 2], terminals
   bool [T] (True on each episode's last frame), qpos [T, 2], qvel [T, 2].
   Seeded: the same seed writes the same bytes.

2. `make_env`: the evaluation env exactly as OGBench builds it
   (`ogbench.make_env_and_datasets(name, env_only=True)`), for closed-loop
   episodes (p2v_jax/eval/ogbench_eval.py).

  python -m data_gen.ogbench_maze --dataset=pointmaze-medium-navigate-v0 \
      --out=data/pointmaze-medium-navigate-v0.npz [--seed=0] [--episodes=N]
"""

from __future__ import annotations

import collections
import os
import sys
import time

from absl import app
from absl import flags
import numpy as np

from p2v_jax import files

RECIPES = {  # dataset type -> (episodes, steps per episode)
    "navigate": (1000, 1001),
    "stitch": (5000, 201),
}
GIANT_NAVIGATE = (500, 2001)
ACTION_NOISE = 0.5
STITCH_CELLS = 4
MAZES = ("medium", "large", "giant", "teleport")


def parse_name(name: str) -> tuple[str, str]:
  """'pointmaze-large-stitch-v0' -> ('large', 'stitch'); ValueError else."""
  parts = name.split("-")
  if (len(parts) != 4 or parts[0] != "pointmaze" or parts[1] not in MAZES
      or parts[2] not in RECIPES or parts[3] != "v0"):
    raise ValueError(
        f"{name!r} is not an OGBench PointMaze dataset name "
        f"(pointmaze-{{{','.join(MAZES)}}}-{{navigate,stitch}}-v0)")
  return parts[1], parts[2]


def recipe(name: str) -> tuple[int, int]:
  """(episodes, steps per episode) of OGBench's recipe for `name`."""
  maze, kind = parse_name(name)
  if maze == "giant" and kind == "navigate":
    return GIANT_NAVIGATE
  return RECIPES[kind]


def make_env(name: str):
  """OGBench's evaluation env for a dataset name (TimeLimit-wrapped)."""
  parse_name(name)
  import ogbench  # pylint: disable=import-outside-toplevel
  return ogbench.make_env_and_datasets(name, env_only=True)


def cells(maze_map: np.ndarray) -> tuple[list, list]:
  """All free cells, and those that are not straight hallway cells."""
  free, vertex = [], []
  rows, cols = maze_map.shape
  for i in range(rows):
    for j in range(cols):
      if maze_map[i, j] != 0:
        continue
      free.append((i, j))
      up, down = maze_map[i - 1, j] == 0, maze_map[i + 1, j] == 0
      left, right = maze_map[i, j - 1] == 0, maze_map[i, j + 1] == 0
      if (up and down and not left and not right) or (
          left and right and not up and not down):
        continue
      vertex.append((i, j))
  return free, vertex


def bfs_steps(maze_map: np.ndarray, source: tuple[int, int]) -> np.ndarray:
  """[rows, cols] int cells-to-`source` over free cells (-1 unreachable)."""
  dist = np.full(maze_map.shape, -1, dtype=np.int64)
  dist[source] = 0
  queue = collections.deque([source])
  while queue:
    i, j = queue.popleft()
    for di, dj in ((-1, 0), (0, -1), (1, 0), (0, 1)):
      ni, nj = i + di, j + dj
      if (0 <= ni < maze_map.shape[0] and 0 <= nj < maze_map.shape[1]
          and maze_map[ni, nj] == 0 and dist[ni, nj] == -1):
        dist[ni, nj] = dist[i, j] + 1
        queue.append((ni, nj))
  return dist


def oracle_subgoal(env, bfs: np.ndarray, xy: np.ndarray) -> np.ndarray:
  """The env's `get_oracle_subgoal(xy, goal)` given the goal's BFS map
  (computed once per goal instead of once per step; same answer)."""
  start = env.xy_to_ij(xy)
  best = start
  for di, dj in ((-1, 0), (0, -1), (1, 0), (0, 1)):
    ni, nj = start[0] + di, start[1] + dj
    if (0 <= ni < bfs.shape[0] and 0 <= nj < bfs.shape[1]
        and env.maze_map[ni, nj] == 0 and bfs[ni, nj] < bfs[best]):
      best = (ni, nj)
  return np.asarray(env.ij_to_xy(best), dtype=np.float64)


def generate(name: str, seed: int = 0, episodes: int | None = None,
             progress: bool = True) -> tuple[dict, dict]:
  """(train, val) dicts of arrays in OGBench's format (module docstring)."""
  maze, kind = parse_name(name)
  num_train, steps = recipe(name)
  if episodes is not None:
    num_train = episodes
  num_val = num_train // 10
  env = make_env(name).unwrapped  # the recipe counts steps itself
  np.random.seed(seed)  # the env draws its noise from numpy's global RNG
  rng = np.random.default_rng(seed)
  env.reset(seed=seed)
  free, vertex = cells(env.maze_map)
  bfs_cache = {}

  def bfs_to(goal_xy):
    goal_ij = env.xy_to_ij(goal_xy)
    if goal_ij not in bfs_cache:
      bfs_cache[goal_ij] = bfs_steps(env.maze_map, goal_ij)
    return bfs_cache[goal_ij]

  out = collections.defaultdict(list)
  lengths = []
  start = time.perf_counter()
  for episode in range(num_train + num_val):
    init_ij = free[rng.integers(len(free))]
    if kind == "navigate":
      goal_ij = vertex[rng.integers(len(vertex))]
    else:
      dist = bfs_steps(env.maze_map, init_ij)
      ring = [tuple(c) for c in np.argwhere(dist == STITCH_CELLS)]
      goal_ij = ring[rng.integers(len(ring))] if ring else init_ij
    ob, _ = env.reset(options=dict(task_info=dict(init_ij=init_ij,
                                                  goal_ij=goal_ij)))
    for step in range(steps):
      xy = env.get_xy()
      direction = oracle_subgoal(env, bfs_to(env.cur_goal_xy), xy) - xy
      direction = direction / (np.linalg.norm(direction) + 1e-6)
      action = np.clip(direction + rng.normal(0.0, ACTION_NOISE, 2), -1, 1)
      next_ob, _, _, _, info = env.step(action)
      if info["success"] and kind == "navigate":
        env.set_goal(vertex[rng.integers(len(vertex))])
      out["observations"].append(ob)
      out["actions"].append(action)
      out["terminals"].append(step == steps - 1)
      out["qpos"].append(info["prev_qpos"])
      out["qvel"].append(info["prev_qvel"])
      ob = next_ob
    lengths.append(steps)
    if progress and (episode + 1) % max(1, (num_train + num_val) // 20) == 0:
      rate = sum(lengths) / (time.perf_counter() - start)
      print(f"[{name}] {episode + 1}/{num_train + num_val} episodes, "
            f"{rate:.0f} steps/s", file=sys.stderr, flush=True)
  split = num_train * steps
  train, val = {}, {}
  for key, values in out.items():
    dtype = bool if key == "terminals" else np.float32
    array = np.asarray(values, dtype=dtype)
    train[key], val[key] = array[:split], array[split:]
  del maze
  return train, val


def val_path(path: str) -> str:
  """OGBench's validation file beside a dataset file."""
  if not path.endswith(".npz"):
    raise ValueError(f"{path}: an OGBench dataset file must end in .npz")
  return path[:-len(".npz")] + "-val.npz"


def write(path: str, arrays: dict) -> None:
  with files.atomic_write(path, "wb") as f:
    np.savez_compressed(f, **arrays)


def define_flags() -> None:
  flags.DEFINE_string("dataset", None, "OGBench dataset name.")
  flags.DEFINE_string("out", None, "Output .npz (its -val.npz goes beside).")
  flags.DEFINE_integer("seed", 0, "Seed.")
  flags.DEFINE_integer("episodes", None, "Training episodes (default: the "
                       "recipe's).")
  flags.mark_flags_as_required(["dataset", "out"])


def main(argv: list[str]) -> int:
  del argv
  f = flags.FLAGS
  try:
    val = val_path(f.out)
    start = time.perf_counter()
    train, validation = generate(f.dataset, f.seed, f.episodes)
  except ValueError as e:
    print(f"error: {e}", file=sys.stderr)
    return 1
  write(f.out, train)
  write(val, validation)
  print(f"{f.out}: {len(train['observations'])} frames; {val}: "
        f"{len(validation['observations'])} frames "
        f"({time.perf_counter() - start:.0f} s)")
  return 0


if __name__ == "__main__":
  os.environ.setdefault("MUJOCO_GL", "egl")
  define_flags()
  app.run(main)
