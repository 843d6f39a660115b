"""The canvas every Plan2Vec figure is drawn on: pyplot-free figures, atomic
PNG writes, the arena and its walls, and small shared computations.

Everything here is plain numpy + matplotlib; no JAX. Figures are built as
`matplotlib.figure.Figure` objects and rendered with the Agg canvas, never
through pyplot's global state, so the plots work headless and from worker
threads. Every file is written atomically (files.atomic_write).

Navigation domains live in the arena interior [-ARENA_HALF, ARENA_HALF]^2.
Walls are given as a float array [W, 2, 2] whose rows are
(center_xy, half_size_xy); `None` or an empty [0, 2, 2] array means no walls.
Positions `pos` [N, 2] are ground truth used for plotting only.
"""


import os


import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from p2v_jax import files

ARENA_HALF = 0.28
DPI = 110
FIGSIZE = (5.0, 5.0)

_WALL_COLOR = '0.55'


# --------------------------------------------------------------------------
# Helpers.
# --------------------------------------------------------------------------


def new_figure(figsize=FIGSIZE):
  """Creates a pyplot-free figure bound to an Agg canvas.

  Args:
    figsize: (width, height) in inches.

  Returns:
    A `Figure` with a `FigureCanvasAgg` attached.
  """
  fig = Figure(figsize=figsize, dpi=DPI, layout='constrained')
  FigureCanvasAgg(fig)
  return fig


def save(fig, path):
  """Writes `fig` as a PNG to `path` atomically.

  The parent folder is created if needed. The image is rendered into a
  temporary file in the same folder and then moved onto `path`, so readers
  never see a half-written file and failures leave no debris behind.

  Args:
    fig: The figure to render.
    path: Destination file path (str or os.PathLike).

  Returns:
    The destination path as a str.
  """
  path = os.fspath(path)
  with files.atomic_write(path, 'wb') as f:
    fig.savefig(f, format='png', dpi=DPI)
  return path


def as_walls(walls):
  """Validates walls and returns them as float [W, 2, 2] (W may be 0).

  Args:
    walls: None or array-like [W, 2, 2] of (center_xy, half_size_xy) rows.

  Returns:
    float64 [W, 2, 2].
  """
  if walls is None:
    return np.zeros((0, 2, 2))
  walls = np.asarray(walls, dtype=np.float64)
  if walls.size == 0:
    return np.zeros((0, 2, 2))
  if walls.ndim != 3 or walls.shape[1:] != (2, 2):
    raise ValueError(f'walls must have shape [W, 2, 2], got {walls.shape}')
  return walls


def as_pos(pos, name='pos'):
  """Validates positions and returns them as float [N, 2].

  Args:
    pos: array-like [N, 2].
    name: Argument name for error messages.

  Returns:
    float64 [N, 2].
  """
  pos = np.asarray(pos, dtype=np.float64)
  if pos.ndim != 2 or pos.shape[1] != 2:
    raise ValueError(f'{name} must have shape [N, 2], got {pos.shape}')
  return pos


def draw_arena(ax, walls):
  """Draws the arena border and walls, and frames the axes on the arena.

  Args:
    ax: Matplotlib axes.
    walls: None or float [W, 2, 2] of (center_xy, half_size_xy) rows.
  """
  h = ARENA_HALF
  ax.add_patch(Rectangle((-h, -h), 2 * h, 2 * h, fill=False,
                         edgecolor='black', linewidth=1.5, zorder=1))
  for center, half in as_walls(walls):
    ax.add_patch(Rectangle(tuple(center - half), 2 * half[0], 2 * half[1],
                           facecolor=_WALL_COLOR, edgecolor='0.35',
                           linewidth=0.8, zorder=1.5))
  margin = 0.06 * h
  ax.set_xlim(-h - margin, h + margin)
  ax.set_ylim(-h - margin, h + margin)
  ax.set_aspect('equal')
  ax.set_xlabel('x position')
  ax.set_ylabel('y position')


def binned_median(x, y, n_bins=25):
  """Median of `y` in equal-width bins of `x`.

  Args:
    x: float [M].
    y: float [M].
    n_bins: Number of bins over [min(x), max(x)].

  Returns:
    (centers, medians), each float [B] with B <= n_bins; empty bins are
    dropped.
  """
  if x.size == 0:
    return np.zeros(0), np.zeros(0)
  lo, hi = float(x.min()), float(x.max())
  if hi <= lo:
    return np.array([lo]), np.array([float(np.median(y))])
  edges = np.linspace(lo, hi, n_bins + 1)
  which = np.clip(np.digitize(x, edges) - 1, 0, n_bins - 1)
  centers, medians = [], []
  for b in range(n_bins):
    sel = which == b
    if np.any(sel):
      centers.append(0.5 * (edges[b] + edges[b + 1]))
      medians.append(float(np.median(y[sel])))
  return np.asarray(centers), np.asarray(medians)


def position_colors(pos):
  """A 2-D colour map of position: RGB from normalised (x, y).

  Corners map to blue (low x, low y), magenta (high x, low y), green-cyan
  (low x, high y) and yellow (high x, high y).

  Args:
    pos: float [N, 2].

  Returns:
    float [N, 3] RGB in [0, 1].
  """
  lo = pos.min(axis=0) if len(pos) else np.zeros(2)
  span = (pos.max(axis=0) - lo) if len(pos) else np.ones(2)
  span = np.where(span > 0, span, 1.0)
  n = np.clip((pos - lo) / span, 0.0, 1.0)
  xn, yn = n[:, 0], n[:, 1]
  return np.stack([xn, yn, 1.0 - 0.5 * (xn + yn)], axis=1)


def pca2(embedding, pos):
  """Projects an embedding on its first two principal components.

  Signs are fixed so that PC1 correlates non-negatively with x and PC2 with
  y, which makes the projection easier to compare with the arena layout.

  Args:
    embedding: float [N, d], d >= 1.
    pos: float [N, 2], only used to fix the signs.

  Returns:
    (proj, explained): proj float [N, 2] (second column zero if d == 1 or
    the data has rank < 2), explained float [2] fraction of variance.
  """
  n = embedding.shape[0]
  proj = np.zeros((n, 2))
  explained = np.zeros(2)
  if n == 0:
    return proj, explained
  centered = embedding - embedding.mean(axis=0, keepdims=True)
  if embedding.shape[1] == 1:
    proj[:, 0] = centered[:, 0]
    explained[0] = 1.0 if np.any(centered) else 0.0
  else:
    _, s, vt = np.linalg.svd(centered, full_matrices=False)
    k = min(2, vt.shape[0])
    proj[:, :k] = centered @ vt[:k].T
    total = float(np.sum(s ** 2))
    if total > 0:
      explained[:k] = s[:k] ** 2 / total
  for j in range(2):
    c = pos[:, j] - pos[:, j].mean()
    if float(np.dot(proj[:, j], c)) < 0:
      proj[:, j] = -proj[:, j]
  return proj, explained
