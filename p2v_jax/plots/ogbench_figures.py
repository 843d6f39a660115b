"""OGBench PointMaze figures: executed episodes drawn in the maze.

Positions here are the simulator's ground truth (`info["xy"]`), read for
figures only; the agent never sees them.
"""

from __future__ import annotations

import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from p2v_jax.plots import canvas


def plot_episodes(path, maze_map, cell_xy, maze_unit, traces, goals,
                  successes, title=None):
  """Executed episodes as paths through the maze.

  Each episode is a polyline through its positions, green if it reached
  its goal and red otherwise; its start is a circle and its goal a star of
  the same colour.

  Args:
    path: Output PNG path.
    maze_map: int [R, C], 1 for a wall cell.
    cell_xy: callable (i, j) -> (x, y), a cell's centre (the env's
      `ij_to_xy`).
    maze_unit: a cell's side length.
    traces: list of P float arrays [T_p, 2] (NaN rows are skipped).
    goals: float [P, 2] goal positions.
    successes: bool [P].
    title: Optional axes title.

  Returns:
    The path written, as a str.
  """
  maze_map = np.asarray(maze_map)
  goals = canvas.as_pos(goals, 'goals')
  successes = np.asarray(successes, bool).reshape(-1)
  if len(traces) != len(goals) or len(goals) != len(successes):
    raise ValueError(f'{len(traces)} traces, {len(goals)} goals and '
                     f'{len(successes)} successes')
  fig = canvas.new_figure()
  ax = fig.add_subplot()
  half = maze_unit / 2
  for i, j in zip(*np.nonzero(maze_map)):
    x, y = cell_xy((i, j))
    ax.add_patch(Rectangle((x - half, y - half), maze_unit, maze_unit,
                           facecolor='0.55', edgecolor='none', zorder=1))
  for trace, goal, ok in zip(traces, goals, successes):
    xy = canvas.as_pos(trace, 'trace')
    xy = xy[~np.isnan(xy).any(1)]
    color = 'tab:green' if ok else 'tab:red'
    if len(xy):
      ax.plot(xy[:, 0], xy[:, 1], color=color, linewidth=1.0, alpha=0.7,
              zorder=3)
      ax.scatter([xy[0, 0]], [xy[0, 1]], marker='o', s=24, color=color,
                 edgecolors='black', linewidths=0.5, zorder=4)
    ax.scatter([goal[0]], [goal[1]], marker='*', s=120, color=color,
               edgecolors='black', linewidths=0.5, zorder=5)
  rows, cols = maze_map.shape
  x0, y0 = cell_xy((0, 0))
  x1, y1 = cell_xy((rows - 1, cols - 1))
  ax.set_xlim(min(x0, x1) - half, max(x0, x1) + half)
  ax.set_ylim(min(y0, y1) - half, max(y0, y1) + half)
  ax.set_aspect('equal')
  ax.set_xlabel('x position')
  ax.set_ylabel('y position')
  n_ok = int(successes.sum())
  handles = [
      Line2D([], [], color='tab:green', label=f'reached goal: {n_ok}'),
      Line2D([], [], color='tab:red', label=f'failed: {len(goals) - n_ok}'),
  ]
  fig.legend(handles=handles, loc='outside lower center', ncol=2, fontsize=8)
  ax.set_title(title or f'{n_ok} of {len(goals)} episodes reached the goal',
               fontsize=9)
  return canvas.save(fig, path)
