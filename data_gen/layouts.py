"""Arena layouts: axis-aligned wall boxes read from small JSON files.

A layout file looks like

  {"name": "table",
   "walls": [{"center": [0.0, 0.0], "half_size": [0.05, 0.05]}]}

in arena coordinates. The arena interior is [-ARENA_HALF, ARENA_HALF]^2; its
four border walls are implied and never listed. The agent is an axis-aligned
square of half-size AGENT_HALF; a point is "free" when the agent centred there
lies inside the interior and overlaps no wall box.

Numpy only: this module never imports mujoco or jax.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os

import numpy as np

from p2v_jax.data.dataset import DataError

ARENA_HALF = 0.28
AGENT_HALF = 0.04

LAYOUT_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)),
                          "layouts")

# Candidate agent centres per axis for the "is there any free space" check.
_FREE_SPACE_GRID = 200
# Slack for walls that touch the arena border exactly (e.g. x = -0.28).
_BORDER_TOLERANCE = 1e-9
_TOP_LEVEL_KEYS = ("name", "walls")
_WALL_KEYS = ("center", "half_size")


@dataclasses.dataclass(frozen=True, eq=False)
class Layout:
  """An arena layout.

  Attributes:
    name: layout name (e.g. "c_maze").
    walls: float64 [W, 2, 2]; walls[i, 0] is the centre (x, y) of wall box i
      and walls[i, 1] its half size (hx, hy). W may be 0. Read-only.
    source: path of the JSON file the layout was read from.
  """

  name: str
  walls: np.ndarray
  source: str

  def is_free(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Whether the agent centred at each point fits in free space.

    Touching a wall or the border counts as free; overlapping does not.

    Args:
      points: float [M, 2] candidate agent centres (x, y).
      margin: extra clearance added to the agent's half size. A negative
        margin tolerates that much penetration.

    Returns:
      bool [M].
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    half = AGENT_HALF + margin
    limit = ARENA_HALF - half
    free = np.all(np.abs(points) <= limit + _BORDER_TOLERANCE, axis=1)
    if len(self.walls):
      centers = self.walls[None, :, 0, :]  # [1, W, 2]
      reach = self.walls[None, :, 1, :] + half  # [1, W, 2]
      gap = np.abs(points[:, None, :] - centers)  # [M, W, 2]
      overlap = np.all(gap < reach - _BORDER_TOLERANCE, axis=2)  # [M, W]
      free &= ~np.any(overlap, axis=1)
    return free

  def sample_free(self, rng: np.random.Generator, n: int,
                  max_rounds: int = 100) -> np.ndarray:
    """Uniform samples of free agent centres, by rejection.

    Args:
      rng: numpy random generator (consumed deterministically).
      n: number of points wanted.
      max_rounds: number of vectorised proposal batches before giving up.

    Returns:
      float64 [n, 2].

    Raises:
      DataError: if fewer than n free points were found in max_rounds batches.
    """
    limit = ARENA_HALF - AGENT_HALF
    found = []
    num_found = 0
    batch = max(2 * n, 256)
    for _ in range(max_rounds):
      if num_found >= n:
        break
      proposals = rng.uniform(-limit, limit, size=(batch, 2))
      accepted = proposals[self.is_free(proposals)]
      found.append(accepted)
      num_found += len(accepted)
    if num_found < n:
      raise DataError(
          f"{self.source}: could only sample {num_found} of {n} free points "
          f"in {max_rounds} rounds of {batch}; the free space is too small")
    return np.concatenate(found, axis=0)[:n]


def known_layouts() -> list[str]:
  """Names of the layouts shipped in data_gen/layouts/, sorted."""
  if not os.path.isdir(LAYOUT_DIR):
    return []
  return sorted(f[:-len(".json")] for f in os.listdir(LAYOUT_DIR)
                if f.endswith(".json"))


def resolve_layout_path(name_or_path: str) -> str:
  """The JSON path for a bare layout name, or the argument itself.

  Raises:
    DataError: a bare name that is not a shipped layout.
  """
  is_bare_name = "/" not in name_or_path and not name_or_path.endswith(
      ".json")
  if not is_bare_name:
    return name_or_path
  path = os.path.join(LAYOUT_DIR, name_or_path + ".json")
  if not os.path.exists(path):
    raise DataError(
        f"{name_or_path}: unknown layout name; known layouts: "
        f"{', '.join(known_layouts()) or '(none)'} (or give a path to a "
        ".json file)")
  return path


def load_layout(name_or_path: str) -> Layout:
  """Reads and validates a layout.

  Args:
    name_or_path: a bare name (no '/' and no '.json' suffix) of a layout in
      data_gen/layouts/, or a path to a layout JSON file.

  Returns:
    The Layout.

  Raises:
    DataError: with a one-line message naming the file and the problem.
  """
  path = resolve_layout_path(name_or_path)

  def fail(message):
    raise DataError(f"{path}: {message}")

  if not os.path.exists(path):
    fail("layout file does not exist")
  try:
    with open(path, encoding="utf-8") as f:
      text = f.read()
  except (OSError, UnicodeDecodeError) as e:
    fail(f"cannot read layout file ({type(e).__name__}: {e})")
  try:
    spec = json.loads(text)
  except json.JSONDecodeError as e:
    fail(f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}")

  if not isinstance(spec, dict):
    fail(f"top level must be a JSON object, got {type(spec).__name__}")
  unknown = sorted(set(spec) - set(_TOP_LEVEL_KEYS))
  if unknown:
    fail(f"unknown key(s) {unknown}; expected {list(_TOP_LEVEL_KEYS)}")
  if "walls" not in spec:
    fail("missing key 'walls' (a list of {\"center\": [x, y], "
         "\"half_size\": [hx, hy]}; use [] for no walls)")
  default_name = os.path.splitext(os.path.basename(path))[0]
  name = spec.get("name", default_name)
  if not isinstance(name, str) or not name:
    fail(f"'name' must be a non-empty string, got {name!r}")
  walls = _parse_walls(spec["walls"], fail)

  layout = Layout(name=name, walls=walls, source=path)
  if not _has_free_space(layout):
    fail(f"no free space for the agent (half size {AGENT_HALF}) on a "
         f"{_FREE_SPACE_GRID}x{_FREE_SPACE_GRID} grid of candidate centres")
  return layout


def _parse_walls(raw_walls, fail) -> np.ndarray:
  """Validates the 'walls' list; returns read-only float64 [W, 2, 2]."""
  if not isinstance(raw_walls, list):
    fail(f"'walls' must be a list, got {type(raw_walls).__name__}")
  rows = []
  for index, wall in enumerate(raw_walls):
    where = f"wall {index}"
    if not isinstance(wall, dict):
      fail(f"{where} must be an object with 'center' and 'half_size', got "
           f"{type(wall).__name__}")
    missing = [k for k in _WALL_KEYS if k not in wall]
    if missing:
      fail(f"{where} is missing {missing}")
    unknown = sorted(set(wall) - set(_WALL_KEYS))
    if unknown:
      fail(f"{where} has unknown key(s) {unknown}; expected "
           f"{list(_WALL_KEYS)}")
    center = _parse_pair(wall["center"], f"{where} 'center'", fail)
    half_size = _parse_pair(wall["half_size"], f"{where} 'half_size'", fail)
    if min(half_size) <= 0:
      fail(f"{where} 'half_size' must be positive, got {half_size}")
    low = [c - h for c, h in zip(center, half_size)]
    high = [c + h for c, h in zip(center, half_size)]
    if (min(low) < -ARENA_HALF - _BORDER_TOLERANCE
        or max(high) > ARENA_HALF + _BORDER_TOLERANCE):
      fail(f"{where} spans x [{low[0]:g}, {high[0]:g}], y [{low[1]:g}, "
           f"{high[1]:g}], outside the arena [-{ARENA_HALF}, {ARENA_HALF}]^2")
    rows.append([center, half_size])
  walls = np.asarray(rows, dtype=np.float64).reshape(-1, 2, 2)
  walls.setflags(write=False)
  return walls


def _parse_pair(value, where, fail) -> list[float]:
  """Two finite numbers (bools refused)."""
  if (not isinstance(value, list) or len(value) != 2
      or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                 for v in value)):
    fail(f"{where} must be a list of two numbers, got {json.dumps(value)}")
  if not all(math.isfinite(v) for v in value):
    fail(f"{where} must be finite, got {value}")
  return [float(v) for v in value]


def _has_free_space(layout: Layout) -> bool:
  """Whether any centre on a regular grid over the reachable box is free."""
  limit = ARENA_HALF - AGENT_HALF
  axis = np.linspace(-limit, limit, _FREE_SPACE_GRID)
  grid_x, grid_y = np.meshgrid(axis, axis, indexing="ij")
  candidates = np.stack([grid_x.ravel(), grid_y.ravel()], axis=1)
  return bool(np.any(layout.is_free(candidates)))
