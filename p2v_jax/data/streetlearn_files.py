r"""StreetLearn panoramas on disk: the two layouts, read and written.

Layout "npy", the preprocessed data of geyang/streetlearn that Plan2Vec used:
  ROOT/coords.npy                  object array [P] of {"lat": .., "lng": ..}
  ROOT/view_<res>/chunk_XXXX.npy   JPEG blobs in coords order, 2000 a chunk
                                   (fixed-width bytes 'S', or object arrays)
  ROOT/trajs.npy                   optional: lists of indices into coords
  Object arrays are pickles, and unpickling can run arbitrary code: this
  layout is read only with an explicit allow_pickle=True, for trusted files.
  With several view folders the highest resolution is used.

Layout "csv", this project's plain layout (no pickle anywhere):
  ROOT/panoramas.csv   header `id,lat,lng,heading` (extra columns ignored),
                       one row per panorama:
                         id       letters, digits, '_', '-', '.' (not first);
                                  unique; names the image file
                         lat, lng WGS84 degrees, |lat| <= 90, |lng| <= 180
                         heading  degrees clockwise from north of the
                                  panorama's centre column; empty = unknown
  ROOT/images/<id>.jpg one JPEG per panorama (equirectangular, e.g. 208x416)
  ROOT/trajectories.csv  optional: header `traj,t,id`; each trajectory's rows
                       contiguous with t = 0, 1, ...
  ROOT/meta.json       optional JSON object; `node_spacing_deg` (the street
                       graph's node spacing in lat-corrected degrees) is what
                       radius_spacings counts in
  streetlearn_convert.convert_to_plain turns the first layout into this one.

Every reader checks what it reads and raises one-line DataErrors naming the
file (writing lives in streetlearn_convert.py).
Numpy and Pillow only: this module never imports jax or mujoco.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
import csv
import dataclasses
import io
import json
import math
import os
import re
from typing import Any

import numpy as np
from PIL import Image, ImageFile

from p2v_jax.data.dataset import DataError

IMAGE_SIZE = 64
CSV_COLUMNS = ("id", "lat", "lng", "heading")
TRAJ_COLUMNS = ("traj", "t", "id")
_ID_RE = re.compile(r"^[A-Za-z0-9_-][A-Za-z0-9_.-]*$")


def _one_line(error: BaseException) -> str:
  return f"{type(error).__name__}: {' '.join(str(error).split())}"


# Images.


def decode_panorama(data: bytes, where: str,
                    size: int = IMAGE_SIZE) -> np.ndarray:
  """One JPEG panorama as a square grey image.

  Args:
    data: the JPEG bytes.
    where: what to name in errors (a path, or "path[k]").
    size: side S of the output.

  Returns:
    uint8 [S, S]: PIL 'L' (BT.601 luma), resized bicubic, aspect squashed.

  Raises:
    DataError: not a JPEG, or truncated / corrupt.
  """
  try:
    with Image.open(io.BytesIO(data)) as im:
      if im.format != "JPEG":
        raise DataError(f"{where}: not a JPEG (found {im.format} data)")
      im.load()
      grey = im.convert("L").resize((size, size), Image.Resampling.BICUBIC)
  except DataError:
    raise
  except Exception as e:  # noqa: BLE001  pylint: disable=broad-except
    # Pillow raises OSError, SyntaxError, struct.error, ... on bad data.
    raise DataError(f"{where}: not a readable JPEG, truncated or corrupt "
                    f"({_one_line(e)})") from None
  if (ImageFile.LOAD_TRUNCATED_IMAGES
      and not data.rstrip(b"\0").endswith(b"\xff\xd9")):
    raise DataError(f"{where}: truncated JPEG (no end-of-image marker)")
  return np.asarray(grey, dtype=np.uint8)


# Sources: what a folder holds, with images read lazily.


@dataclasses.dataclass(frozen=True)
class Source:
  """The panoramas of a folder (P of them); images are read on demand.

  ids: str [P]; lat, lng: float64 [P] degrees; heading: float64 [P] (NaN
  unknown); trajectories: stored index lists or None; meta: meta.json.
  """

  root: str
  layout: str
  ids: np.ndarray
  lat: np.ndarray
  lng: np.ndarray
  heading: np.ndarray
  trajectories: list[np.ndarray] | None
  meta: dict[str, Any]
  view: str
  reader: Callable[[np.ndarray], Iterator[tuple[int, bytes, str]]]

  def jpegs(self, indices: np.ndarray) -> Iterator[tuple[int, bytes, str]]:
    """(index, JPEG bytes, where) for the given source indices."""
    return self.reader(np.asarray(indices, dtype=np.int64))


def open_source(root: str | os.PathLike, *,
                allow_pickle: bool = False) -> Source:
  """Reads a folder's coordinates (either layout); images stay on disk.

  Raises:
    DataError: naming the offending path.
  """
  root = os.fspath(root)
  if not os.path.isdir(root):
    raise DataError(f"{root}: folder does not exist")
  if os.path.exists(os.path.join(root, "panoramas.csv")):
    return _open_csv(root)
  has_views = any(name.startswith("view_") for name in os.listdir(root))
  if os.path.exists(os.path.join(root, "coords.npy")) or has_views:
    return _open_npy(root, allow_pickle)
  raise DataError(f"{root}: neither panoramas.csv (plain layout) nor "
                  "coords.npy + view_<res>/ (geyang/streetlearn layout)")


def _check_coords(lat: np.ndarray, lng: np.ndarray,
                  where: Callable[[int], str]) -> None:
  bad = ~(np.isfinite(lat) & np.isfinite(lng) & (np.abs(lat) <= 90)
          & (np.abs(lng) <= 180))
  if np.any(bad):
    k = int(np.nonzero(bad)[0][0])
    raise DataError(f"{where(k)}: coordinates out of range or NaN "
                    f"(lat={lat[k]}, lng={lng[k]}; need |lat| <= 90, "
                    f"|lng| <= 180) in {int(bad.sum())} row(s)")


def _check_trajectories(trajs: list[np.ndarray], count: int,
                        path: str) -> None:
  for k, traj in enumerate(trajs):
    if len(traj) == 0 or traj.min() < 0 or traj.max() >= count:
      raise DataError(f"{path}: trajectory {k} is empty or indexes outside "
                      f"the {count} panoramas")


def _load_npy(path: str, allow_pickle: bool) -> np.ndarray:
  """np.load of one .npy; pickles only with allow_pickle."""
  if not os.path.isfile(path):
    raise DataError(f"{path}: file does not exist")
  with open(path, "rb") as f:
    head = f.read(64)
  if head.startswith(b"version https://git-lfs"):
    raise DataError(f"{path}: a git-lfs pointer, not the data (run "
                    "`git lfs pull` in the dataset repository)")
  if not head.startswith(b"\x93NUMPY"):
    raise DataError(f"{path}: not a .npy file")
  try:
    return np.load(path, allow_pickle=False)
  except ValueError as e:
    if "pickle" not in str(e).lower():
      raise DataError(f"{path}: truncated or corrupt .npy "
                      f"({_one_line(e)})") from None
  except Exception as e:  # noqa: BLE001  pylint: disable=broad-except
    raise DataError(f"{path}: truncated or corrupt .npy "
                    f"({_one_line(e)})") from None
  if not allow_pickle:
    raise DataError(f"{path}: a pickled object array; unpickling can run "
                    "arbitrary code, so it is refused: pass "
                    "allow_pickle=True (--allow_pickle) only if you trust "
                    "this file")
  try:
    return np.load(path, allow_pickle=True)
  except Exception as e:  # noqa: BLE001  pylint: disable=broad-except
    raise DataError(f"{path}: truncated or corrupt .npy "
                    f"({_one_line(e)})") from None


def _npy_length(path: str) -> int:
  """Items in a 1-D .npy of blobs, from its header only."""
  try:
    with open(path, "rb") as f:
      if f.read(64).startswith(b"version https://git-lfs"):
        raise DataError(f"{path}: a git-lfs pointer, not the data (run "
                        "`git lfs pull` in the dataset repository)")
      f.seek(0)
      version = np.lib.format.read_magic(f)
      if version == (1, 0):
        shape, _, dtype = np.lib.format.read_array_header_1_0(f)
      else:
        shape, _, dtype = np.lib.format.read_array_header_2_0(f)
  except DataError:
    raise
  except Exception as e:  # noqa: BLE001  pylint: disable=broad-except
    raise DataError(f"{path}: not a readable .npy file "
                    f"({_one_line(e)})") from None
  if len(shape) != 1 or dtype.kind not in "SO":
    raise DataError(f"{path}: expected a 1-D array of JPEG blobs, found "
                    f"{dtype} {shape}")
  return int(shape[0])


def _open_npy(root: str, allow_pickle: bool) -> Source:
  coords_path = os.path.join(root, "coords.npy")
  coords = _load_npy(coords_path, allow_pickle)
  if coords.dtype.names and {"lat", "lng"} <= set(coords.dtype.names):
    lat = coords["lat"].astype(np.float64).reshape(-1)
    lng = coords["lng"].astype(np.float64).reshape(-1)
  else:
    if coords.ndim != 1 or coords.dtype != object:
      raise DataError(f"{coords_path}: expected an object array of "
                      f"{{lat, lng}} dicts, found {coords.dtype} "
                      f"{coords.shape}")
    lat = np.empty(len(coords))
    lng = np.empty(len(coords))
    for k, c in enumerate(coords):
      try:
        lat[k], lng[k] = float(c["lat"]), float(c["lng"])
      except (TypeError, KeyError, ValueError, IndexError):
        raise DataError(f"{coords_path}: entry {k} is not a {{lat, lng}} "
                        f"dict of numbers ({str(c)[:60]!r})") from None
  if len(lat) == 0:
    raise DataError(f"{coords_path}: no panoramas")
  _check_coords(lat, lng, lambda k: f"{coords_path} (entry {k})")

  views = sorted((name for name in os.listdir(root)
                  if name.startswith("view_")
                  and os.path.isdir(os.path.join(root, name))),
                 key=lambda n: (len(n), n))
  if not views:
    raise DataError(f"{os.path.join(root, 'view_<res>')}: no view folder "
                    "of JPEG chunks")
  view = views[-1]
  view_dir = os.path.join(root, view)
  chunks = sorted(n for n in os.listdir(view_dir)
                  if n.startswith("chunk_") and n.endswith(".npy"))
  if not chunks:
    raise DataError(f"{view_dir}: no chunk_XXXX.npy files")
  paths = [os.path.join(view_dir, n) for n in chunks]
  lengths = np.array([_npy_length(p) for p in paths], np.int64)
  starts = np.concatenate([[0], np.cumsum(lengths)])
  if starts[-1] != len(lat):
    raise DataError(f"{view_dir}: {starts[-1]} JPEG blobs in {len(paths)} "
                    f"chunk(s) but {coords_path} has {len(lat)} panoramas")

  def reader(indices):
    order = np.argsort(indices, kind="stable")
    chunk_of = np.searchsorted(starts, indices, side="right") - 1
    loaded, loaded_c = None, -1
    for k in order:
      c = int(chunk_of[k])
      if c != loaded_c:
        loaded, loaded_c = _load_npy(paths[c], allow_pickle), c
        if loaded.ndim != 1 or len(loaded) != lengths[c]:
          raise DataError(f"{paths[c]}: header and data disagree")
      item = int(indices[k] - starts[c])
      blob = loaded[item]
      where = f"{paths[c]}[{item}]"
      if not isinstance(blob, (bytes, np.bytes_)):
        raise DataError(f"{where}: not JPEG bytes ({type(blob).__name__})")
      yield int(indices[k]), bytes(blob), where

  trajs = None
  trajs_path = os.path.join(root, "trajs.npy")
  if os.path.exists(trajs_path):
    raw = _load_npy(trajs_path, allow_pickle)
    try:
      trajs = [np.asarray(t, dtype=np.int64).reshape(-1) for t in raw]
    except (TypeError, ValueError):
      raise DataError(f"{trajs_path}: not lists of panorama indices") from None
    _check_trajectories(trajs, len(lat), trajs_path)
  count = len(lat)
  return Source(root=root, layout="npy",
                ids=np.array([str(k) for k in range(count)]),
                lat=lat, lng=lng, heading=np.full(count, np.nan),
                trajectories=trajs, meta={}, view=view, reader=reader)


def _parse_float(text: str, path: str, line: int, column: str,
                 allow_empty: bool = False) -> float:
  text = text.strip()
  if allow_empty and not text:
    return math.nan
  try:
    return float(text)
  except ValueError:
    raise DataError(f"{path}: line {line}: {column}={text!r} is not a "
                    "number") from None


def _read_csv_rows(path: str, columns: tuple[str, ...]):
  """(header index of each column, [(line, row)]) of a CSV file."""
  try:
    with open(path, newline="", encoding="utf-8") as f:
      rows = list(csv.reader(f))
  except (OSError, UnicodeDecodeError, csv.Error) as e:
    raise DataError(f"{path}: unreadable CSV ({_one_line(e)})") from None
  if not rows:
    raise DataError(f"{path}: empty file; expected the header "
                    f"{','.join(columns)}")
  header = [h.strip() for h in rows[0]]
  missing = [c for c in columns if c not in header]
  if missing:
    raise DataError(f"{path}: missing column(s) {missing}; the header is "
                    f"{header}")
  body = []
  for line, row in enumerate(rows[1:], start=2):
    if not row or not "".join(row).strip():
      continue
    if len(row) != len(header):
      raise DataError(f"{path}: line {line} has {len(row)} fields; the "
                      f"header has {len(header)}")
    body.append((line, row))
  return {c: header.index(c) for c in columns}, body


def _open_csv(root: str) -> Source:
  path = os.path.join(root, "panoramas.csv")
  col, body = _read_csv_rows(path, CSV_COLUMNS)
  if not body:
    raise DataError(f"{path}: no panoramas")
  ids, lines = [], []
  lat, lng, heading = (np.empty(len(body)) for _ in range(3))
  seen = {}
  for k, (line, row) in enumerate(body):
    pid = row[col["id"]].strip()
    if not _ID_RE.match(pid):
      raise DataError(f"{path}: line {line}: id {pid!r} must be letters, "
                      "digits, '_', '-' or '.' (not first)")
    if pid in seen:
      raise DataError(f"{path}: line {line}: id {pid!r} repeats line "
                      f"{seen[pid]}")
    seen[pid] = line
    ids.append(pid)
    lines.append(line)
    lat[k] = _parse_float(row[col["lat"]], path, line, "lat")
    lng[k] = _parse_float(row[col["lng"]], path, line, "lng")
    heading[k] = _parse_float(row[col["heading"]], path, line, "heading",
                              allow_empty=True)
  _check_coords(lat, lng, lambda k: f"{path}: line {lines[k]}")
  images = os.path.join(root, "images")
  if not os.path.isdir(images):
    raise DataError(f"{images}: folder does not exist (one <id>.jpg per "
                    "panorama)")

  meta = {}
  meta_path = os.path.join(root, "meta.json")
  if os.path.exists(meta_path):
    try:
      with open(meta_path, encoding="utf-8") as f:
        meta = json.load(f)
    except (OSError, ValueError) as e:
      raise DataError(f"{meta_path}: not a JSON file "
                      f"({_one_line(e)})") from None
    if not isinstance(meta, dict):
      raise DataError(f"{meta_path}: not a JSON object")

  trajs = None
  traj_path = os.path.join(root, "trajectories.csv")
  if os.path.exists(traj_path):
    trajs = _read_trajectories_csv(traj_path, ids)

  def reader(indices):
    for k in indices:
      image = os.path.join(images, f"{ids[k]}.jpg")
      try:
        with open(image, "rb") as f:
          data = f.read()
      except FileNotFoundError:
        raise DataError(f"{image}: file does not exist") from None
      except OSError as e:
        raise DataError(f"{image}: unreadable ({_one_line(e)})") from None
      yield int(k), data, image

  return Source(root=root, layout="csv", ids=np.array(ids), lat=lat,
                lng=lng, heading=heading, trajectories=trajs, meta=meta,
                view="images", reader=reader)


def _read_trajectories_csv(path: str, ids: list[str]) -> list[np.ndarray]:
  """trajectories.csv as int64 arrays of row indices into `ids`."""
  col, body = _read_csv_rows(path, TRAJ_COLUMNS)
  index = {pid: k for k, pid in enumerate(ids)}
  trajs, current, key, seen = [], [], None, set()
  for line, row in body:
    name, pid = row[col["traj"]].strip(), row[col["id"]].strip()
    t = _parse_float(row[col["t"]], path, line, "t")
    if pid not in index:
      raise DataError(f"{path}: line {line}: unknown panorama id {pid!r}")
    if name != key:
      if name in seen:
        raise DataError(f"{path}: line {line}: trajectory {name!r} is not "
                        "contiguous")
      if current:
        trajs.append(np.array(current, np.int64))
      current, key = [], name
      seen.add(name)
    if t != len(current):
      raise DataError(f"{path}: line {line}: t={row[col['t']].strip()} "
                      f"but expected {len(current)}")
    current.append(index[pid])
  if current:
    trajs.append(np.array(current, np.int64))
  return trajs


# Geometry.
