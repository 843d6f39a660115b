r"""StreetLearn panoramas: subsets, geometry and random-walk datasets.

The two on-disk layouts (geyang/streetlearn's pickled "npy" one, read only
with allow_pickle=True, and this project's plain "csv" one) are read and
written by `streetlearn_files`; its public names are re-exported here.

Geometry (as in the original): a subset is the panoramas inside a (lng, lat)
bounding box (SUBSETS; "small" also drops two strips; "all" keeps
everything). Distances use lat-corrected degrees, Δlat × LAT_CORRECTION
(1/0.74), so one unit is about as long north-south as east-west. `pos` maps
(lng, lat-corrected) of a subset into the unit box with ONE scale (the larger
extent becomes 1), so L2 in `pos` is proportional to ground distance; it is
ground truth for evaluation only. Images become S×S grey (PIL 'L', aspect
squashed, bicubic; the original used cv2 INTER_CUBIC, which does not
antialias, so pixels differ slightly).

Trajectories are random walks (the original traj_gen): a pass starts at a
random uncovered panorama and steps to a uniformly chosen uncovered neighbour
(L1 lat-corrected distance < radius; the original's exp(-d)/T weights are
uniform to 1e-4) until none is left; every traj_len nodes the walk is cut
and a new trajectory starts at the next node. A one-node trajectory (an
orphan) gets one random neighbour (covered or not) appended, or is dropped
when it has none. `coverage` passes are made.

Numpy only (Pillow through streetlearn_files): never imports jax or mujoco.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

import numpy as np

from p2v_jax.data.dataset import DataError, TrajectoryDataset
# re-exported: the layouts were part of this module's interface
from p2v_jax.data.streetlearn_convert import (  # noqa: F401  pylint: disable=unused-import
    convert_to_plain, staged_folder, write_panoramas_csv)
from p2v_jax.data.streetlearn_files import (  # noqa: F401  pylint: disable=unused-import
    CSV_COLUMNS, IMAGE_SIZE, TRAJ_COLUMNS, Source, decode_panorama,
    open_source)

LAT_CORRECTION = 1.0 / 0.74
DEFAULT_RADIUS_DEG = 2.5e-4
SUBSETS = {
    "tiny": (-73.997, 40.7289, 0.002, 0.0015),
    "small": (-73.9966, 40.7282, 0.0042, 0.0035),
    "medium": (-73.998, 40.7269, 0.00651, 0.00475),
    "large": (-73.997, 40.726, 0.01, 0.008),
    "xl": (-73.997, 40.726, 0.02, 0.016),
}
# "small" drops lng > x0 + 0.003 where lat is in the bottom or top 15 %.
SMALL_STRIP_DX = 0.003
SMALL_STRIP_FRACTION = 0.15


# Geometry.


def select_subset(lng: np.ndarray, lat: np.ndarray, subset: str) -> np.ndarray:
  """Indices (ascending, int64 [P]) of the panoramas in a named subset.

  Args:
    lng, lat: float [N] degrees.
    subset: a key of SUBSETS, or "all".

  Raises:
    ValueError: unknown subset name.
  """
  lng = np.asarray(lng, np.float64)
  lat = np.asarray(lat, np.float64)
  if subset == "all":
    return np.arange(len(lng), dtype=np.int64)
  if subset not in SUBSETS:
    raise ValueError(f"unknown subset {subset!r}; expected 'all' or one of "
                     f"{sorted(SUBSETS)}")
  x0, y0, w, h = SUBSETS[subset]
  keep = (lng >= x0) & (lng <= x0 + w) & (lat >= y0) & (lat <= y0 + h)
  if subset == "small":
    strip = (lng > x0 + SMALL_STRIP_DX) & (
        (lat < y0 + SMALL_STRIP_FRACTION * h)
        | (lat > y0 + (1 - SMALL_STRIP_FRACTION) * h))
    keep &= ~strip
  return np.nonzero(keep)[0].astype(np.int64)


def normalise(lng: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, dict]:
  """(lng, lat-corrected) into the unit box with one scale.

  Returns:
    pos: float32 [P, 2], x = (lng - min lng) / s, y = (lat - min lat) *
      LAT_CORRECTION / s, s = the larger of the two extents (1 when both
      are 0), so min is 0 and the larger extent ends at 1.
    info: origin_lng, origin_lat, deg_per_unit (= s, lat-corrected degrees).
  """
  lng = np.asarray(lng, np.float64)
  lat = np.asarray(lat, np.float64)
  x = lng - lng.min()
  y = (lat - lat.min()) * LAT_CORRECTION
  scale = float(max(x.max(), y.max()))
  if scale <= 0:
    scale = 1.0
  pos = np.stack([x / scale, y / scale], axis=1).astype(np.float32)
  return pos, dict(origin_lng=float(lng.min()), origin_lat=float(lat.min()),
                   deg_per_unit=scale, lat_correction=LAT_CORRECTION)


def corrected_xy(lng: np.ndarray, lat: np.ndarray) -> np.ndarray:
  """float64 [P, 2] (lng, lat × LAT_CORRECTION) in degrees."""
  return np.stack([np.asarray(lng, np.float64),
                   np.asarray(lat, np.float64) * LAT_CORRECTION], axis=1)


def median_spacing(points: np.ndarray, chunk: int = 256) -> float:
  """Median over points of the L2 distance to the nearest other point.

  Args:
    points: float [P, 2]; P >= 2 (else 0.0 is returned).
  """
  points = np.asarray(points, np.float64)
  if len(points) < 2:
    return 0.0
  points = points - points.mean(axis=0)  # no cancellation in the squares
  nearest = np.empty(len(points))
  sq = np.sum(points**2, axis=1)
  for begin in range(0, len(points), chunk):
    block = points[begin:begin + chunk]
    d2 = sq[begin:begin + chunk, None] + sq[None, :] - 2 * block @ points.T
    d2[np.arange(len(block)), np.arange(begin, begin + len(block))] = np.inf
    nearest[begin:begin + chunk] = d2.min(axis=1)
  return float(np.median(np.sqrt(np.maximum(nearest, 0.0))))


def neighbour_lists(lng: np.ndarray, lat: np.ndarray,
                    radius_deg: float) -> list[np.ndarray]:
  """For each panorama, the others at L1 lat-corrected distance < radius.

  Returns:
    P arrays of int64 indices, ascending.
  """
  xy = corrected_xy(lng, lat)
  order = np.argsort(xy[:, 0], kind="stable")
  xs = xy[order, 0]
  lo = np.searchsorted(xs, xs - radius_deg, side="left")
  hi = np.searchsorted(xs, xs + radius_deg, side="right")
  result = [None] * len(xy)
  for k, i in enumerate(order):
    cand = order[lo[k]:hi[k]]
    d = np.abs(xy[cand] - xy[i]).sum(axis=1)
    result[i] = np.sort(cand[(d < radius_deg) & (cand != i)])
  return result


def random_walks(neighbours: list[np.ndarray], traj_len: int = 10,
                 coverage: int = 4,
                 seed: int = 0) -> tuple[list[np.ndarray], dict[str, int]]:
  """The original traj_gen, `coverage` passes (see the module docstring).

  Args:
    neighbours: per node, int indices of its neighbours.
    traj_len: most nodes per trajectory H (>= 2).
    coverage: number of passes.
    seed: np.random.default_rng seed.

  Returns:
    trajectories: int64 arrays of node indices, 2 <= length <= traj_len.
    stats: orphans_extended, orphans_dropped.
  """
  if traj_len < 2 or coverage < 1:
    raise ValueError(f"traj_len must be >= 2 and coverage >= 1, got "
                     f"{traj_len} and {coverage}")
  rng = np.random.default_rng(seed)
  count = len(neighbours)
  trajs, stats = [], dict(orphans_extended=0, orphans_dropped=0)

  def emit(traj):
    if len(traj) > 1:
      trajs.append(np.array(traj, np.int64))
    elif len(neighbours[traj[0]]):
      stats["orphans_extended"] += 1
      trajs.append(np.array([traj[0], rng.choice(neighbours[traj[0]])],
                            np.int64))
    else:
      stats["orphans_dropped"] += 1

  for _ in range(coverage):
    free = np.ones(count, bool)
    for start in rng.permutation(count):
      if not free[start]:
        continue
      free[start] = False
      traj, node = [int(start)], int(start)
      while True:
        nbrs = neighbours[node]
        nbrs = nbrs[free[nbrs]]
        if len(nbrs) == 0:
          emit(traj)
          break
        node = int(rng.choice(nbrs))
        free[node] = False
        if len(traj) == traj_len:
          emit(traj)
          traj = [node]
        else:
          traj.append(node)
  return trajs, stats


# Subsets of panoramas and trajectory datasets.


@dataclasses.dataclass(frozen=True)
class Panoramas:
  """The P panoramas of one subset (evaluation and dataset building).

  images: uint8 [P, S, S] grey; pos: float32 [P, 2] normalised (ground
  truth); ids: str [P]; index: int64 [P] row in the source; lat, lng,
  heading: float64 [P] degrees; trajectories: stored ones as int64 arrays of
  positions in this subset (or None); meta: subset, counts, scale.
  """

  images: np.ndarray
  pos: np.ndarray
  ids: np.ndarray
  index: np.ndarray
  lat: np.ndarray
  lng: np.ndarray
  heading: np.ndarray
  trajectories: list[np.ndarray] | None
  meta: dict[str, Any]


def load_panoramas(root: str | os.PathLike, subset: str = "all", *,
                   allow_pickle: bool = False,
                   image_size: int = IMAGE_SIZE) -> Panoramas:
  """Reads, decodes and normalises one subset of a folder (either layout).

  Raises:
    DataError: bad input, naming the offending path; an empty subset names
      the folder.
    ValueError: unknown subset.
  """
  source = open_source(root, allow_pickle=allow_pickle)
  index = select_subset(source.lng, source.lat, subset)
  if len(index) == 0:
    raise DataError(
        f"{source.root}: subset {subset!r} (bbox {SUBSETS.get(subset)}) holds "
        f"none of the {len(source.lat)} panoramas (they span lng "
        f"[{source.lng.min():.6f}, {source.lng.max():.6f}], lat "
        f"[{source.lat.min():.6f}, {source.lat.max():.6f}])")
  images = np.empty((len(index), image_size, image_size), np.uint8)
  slot = {int(i): k for k, i in enumerate(index)}
  for i, data, where in source.jpegs(index):
    images[slot[i]] = decode_panorama(data, where, image_size)
  lat, lng = source.lat[index], source.lng[index]
  pos, info = normalise(lng, lat)
  trajs = None
  if source.trajectories is not None:
    trajs = _restrict(source.trajectories, index, len(source.lat))
  spacing_deg = source.meta.get("node_spacing_deg")
  if not isinstance(spacing_deg, (int, float)) or spacing_deg <= 0:
    spacing_deg = median_spacing(corrected_xy(lng, lat))
  meta = dict(source="streetlearn", root=os.path.abspath(source.root),
              layout=source.layout, view=source.view, subset=subset,
              bbox=SUBSETS.get(subset), n_source=len(source.lat),
              n_panoramas=len(index), image_size=int(image_size),
              node_spacing=float(median_spacing(pos)),
              node_spacing_deg=float(spacing_deg), **info)
  if "source" in source.meta:
    meta["generator"] = source.meta["source"]
  return Panoramas(images=images, pos=pos, ids=source.ids[index], index=index,
                   lat=lat, lng=lng, heading=source.heading[index],
                   trajectories=trajs, meta=meta)


def _restrict(trajs: list[np.ndarray], index: np.ndarray,
              count: int) -> list[np.ndarray]:
  """Stored trajectories cut to their runs (>= 2 nodes) inside a subset."""
  where = np.full(count, -1, np.int64)
  where[index] = np.arange(len(index))
  runs = []
  for traj in trajs:
    local = where[traj]
    cuts = np.nonzero(local < 0)[0]
    for piece in np.split(local, cuts):
      piece = piece[piece >= 0]
      if len(piece) >= 2:
        runs.append(piece)
  return runs


def build_dataset(panoramas: Panoramas, *, seed: int = 0, traj_len: int = 10,
                  coverage: int = 4, radius_deg: float | None = None,
                  radius_spacings: float | None = None,
                  trajectories: str = "walk"
                  ) -> tuple[TrajectoryDataset, np.ndarray]:
  """Trajectories over a subset's panoramas as a TrajectoryDataset.

  Args:
    panoramas: from load_panoramas.
    seed, traj_len, coverage: of the random walks.
    radius_deg: neighbour radius (L1, lat-corrected degrees); default
      DEFAULT_RADIUS_DEG (the original's 2.5e-4).
    radius_spacings: instead, the radius in node spacings (meta
      node_spacing_deg: meta.json's value, else the median nearest-neighbour
      distance); for stand-ins with their own spacing.
    trajectories: "walk" (random walks) or "stored" (the folder's own,
      cut to the subset).

  Returns:
    dataset: obs uint8 [N, S, S], traj_id, t, pos float32 [N, 2] (ground
      truth), meta (subset, counts, radius, node_spacing; no per-frame list).
    frame_panorama: int64 [N], each frame's position in `panoramas`.

  Raises:
    DataError: no trajectory could be made.
    ValueError: bad arguments.
  """
  meta = dict(panoramas.meta)
  if trajectories == "walk":
    if radius_deg is not None and radius_spacings is not None:
      raise ValueError("give radius_deg or radius_spacings, not both")
    if radius_spacings is not None:
      radius_deg = radius_spacings * meta["node_spacing_deg"]
    elif radius_deg is None:
      radius_deg = DEFAULT_RADIUS_DEG
    if not radius_deg > 0:
      raise ValueError(f"the neighbour radius must be > 0, got {radius_deg}")
    nbrs = neighbour_lists(panoramas.lng, panoramas.lat, radius_deg)
    trajs, stats = random_walks(nbrs, traj_len=traj_len, coverage=coverage,
                                seed=seed)
    meta.update(trajectories="walk", seed=int(seed), traj_len=int(traj_len),
                coverage=int(coverage), radius_deg=float(radius_deg),
                radius_spacings=radius_spacings,
                radius=float(radius_deg / meta["deg_per_unit"]),
                mean_degree=float(np.mean([len(n) for n in nbrs])), **stats)
  elif trajectories == "stored":
    if panoramas.trajectories is None:
      raise DataError(f"{meta['root']}: no stored trajectories (trajs.npy or "
                      "trajectories.csv)")
    trajs = panoramas.trajectories
    meta.update(trajectories="stored")
  else:
    raise ValueError(f"trajectories must be 'walk' or 'stored', got "
                     f"{trajectories!r}")
  if not trajs:
    raise DataError(f"{meta['root']}: no trajectory of >= 2 panoramas in "
                    f"subset {meta['subset']!r} (radius too small?)")
  frame = np.concatenate(trajs)
  lengths = np.array([len(t) for t in trajs])
  visits = np.bincount(frame, minlength=len(panoramas.pos))
  meta.update(n_trajectories=len(trajs), n_frames=len(frame),
              min_visits=int(visits.min()), unvisited=int(np.sum(visits == 0)),
              mean_traj_len=float(lengths.mean()))
  dataset = TrajectoryDataset(
      obs=panoramas.images[frame],
      traj_id=np.repeat(np.arange(len(trajs), dtype=np.int32), lengths),
      t=np.concatenate([np.arange(n, dtype=np.int32) for n in lengths]),
      pos=panoramas.pos[frame], meta=meta)
  return dataset, frame


def load_streetlearn(root: str | os.PathLike, subset: str, *,
                     allow_pickle: bool = False, seed: int = 0,
                     traj_len: int = 10, coverage: int = 4,
                     radius_deg: float | None = None,
                     radius_spacings: float | None = None,
                     trajectories: str = "walk",
                     image_size: int = IMAGE_SIZE) -> TrajectoryDataset:
  """A subset of a StreetLearn folder (either layout) as a dataset.

  load_panoramas + build_dataset; see them for the arguments. Panorama-level
  arrays for evaluation: load_panoramas(root, subset).

  Raises:
    DataError: bad input, naming the offending path.
  """
  panoramas = load_panoramas(root, subset, allow_pickle=allow_pickle,
                             image_size=image_size)
  dataset, _ = build_dataset(panoramas, seed=seed, traj_len=traj_len,
                             coverage=coverage, radius_deg=radius_deg,
                             radius_spacings=radius_spacings,
                             trajectories=trajectories)
  return dataset


# Writing the plain layout.
