"""Tests of the StreetLearn loaders, subsets, walks, converter and stand-in.

Fixtures are tiny folders written here (never downloaded): 12 panoramas on
a 2 x 6 grid inside the "tiny" bounding box, spaced 1e-4 degrees of
longitude apart and 0.74e-4 of latitude (1e-4 once lat-corrected), with
small synthetic JPEGs.
"""

import io
import json
import os
import subprocess
import sys

import numpy as np
from PIL import Image
import pytest

from data_gen import streetlearn as city_gen
from p2v_jax.data import streetlearn as sl
from p2v_jax.data.dataset import DataError

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LNG0, LAT0 = -73.9965, 40.7295
ROWS, COLS = 2, 6
STEP = 1e-4


def grid_coords():
  """lat, lng float64 [12]: row r, column k at index r * COLS + k."""
  r, k = np.divmod(np.arange(ROWS * COLS), COLS)
  return LAT0 + r * 0.74 * STEP, LNG0 + k * STEP


def jpeg(seed, shape=(16, 32)):
  rng = np.random.default_rng(seed)
  pixels = rng.integers(0, 256, size=(*shape, 3), dtype=np.uint8)
  buffer = io.BytesIO()
  Image.fromarray(pixels).save(buffer, "JPEG", quality=90)
  return buffer.getvalue()


def write_plain(root, lat, lng, blobs=None, trajs=None):
  os.makedirs(os.path.join(root, "images"))
  blobs = blobs or [jpeg(k) for k in range(len(lat))]
  ids = [f"p{k:02d}" for k in range(len(lat))]
  sl.write_panoramas_csv(os.path.join(root, "panoramas.csv"), ids, lat, lng,
                         np.full(len(lat), np.nan))
  for pid, blob in zip(ids, blobs):
    with open(os.path.join(root, "images", f"{pid}.jpg"), "wb") as f:
      f.write(blob)
  if trajs is not None:
    with open(os.path.join(root, "trajectories.csv"), "w") as f:
      f.write("traj,t,id\n")
      for n, traj in enumerate(trajs):
        f.writelines(f"{n},{t},{ids[k]}\n" for t, k in enumerate(traj))
  return str(root)


def write_npy(root, lat, lng, blobs=None, chunk=5, object_chunks=True,
              trajs=None):
  """The geyang/streetlearn layout (pickled coords, chunks of `chunk`)."""
  view = os.path.join(root, "view_512")
  os.makedirs(view)
  blobs = blobs or [jpeg(k) for k in range(len(lat))]
  coords = np.array([dict(lat=a, lng=b) for a, b in zip(lat, lng)])
  np.save(os.path.join(root, "coords.npy"), coords)
  for c in range(0, len(blobs), chunk):
    part = blobs[c:c + chunk]
    array = np.array(part, dtype=object) if object_chunks else np.array(part)
    np.save(os.path.join(view, f"chunk_{c // chunk:04d}.npy"), array)
  if trajs is not None:
    np.save(os.path.join(root, "trajs.npy"),
            np.array([list(t) for t in trajs], dtype=object))
  return str(root)


@pytest.fixture
def plain(tmp_path):
  return write_plain(tmp_path / "plain", *grid_coords())


@pytest.fixture
def npy(tmp_path):
  return write_npy(tmp_path / "npy", *grid_coords(), trajs=[[0, 1, 2], [8, 2]])


def expected_grey(blob):
  with Image.open(io.BytesIO(blob)) as im:
    return np.asarray(im.convert("L").resize((64, 64), Image.BICUBIC))


# Layouts.


def test_plain_layout_loads_with_hand_computed_positions(plain):
  pano = sl.load_panoramas(plain, "tiny")
  assert pano.images.shape == (12, 64, 64) and pano.images.dtype == np.uint8
  np.testing.assert_array_equal(pano.images[7], expected_grey(jpeg(7)))
  assert pano.ids.tolist() == [f"p{k:02d}" for k in range(12)]
  r, k = np.divmod(np.arange(12), COLS)
  # Extents 5e-4 (lng) and 1e-4 (lat-corrected): one scale of 5e-4.
  np.testing.assert_allclose(pano.pos, np.stack([k / 5, r / 5], 1), atol=1e-6)
  assert pano.pos.dtype == np.float32
  assert pano.meta["deg_per_unit"] == pytest.approx(5e-4)
  assert pano.meta["node_spacing"] == pytest.approx(0.2, abs=1e-6)
  assert pano.meta["node_spacing_deg"] == pytest.approx(1e-4)
  assert pano.meta["n_panoramas"] == 12 and pano.meta["layout"] == "csv"
  assert np.isnan(pano.heading).all()


def test_npy_layout_refuses_pickle_without_opt_in(npy):
  with pytest.raises(DataError) as info:
    sl.load_panoramas(npy, "tiny")
  message = str(info.value)
  assert message.startswith(os.path.join(npy, "coords.npy"))
  assert "arbitrary code" in message and "allow_pickle=True" in message
  assert "\n" not in message


@pytest.mark.parametrize("object_chunks", [True, False])
def test_npy_layout_loads_with_opt_in(tmp_path, plain, object_chunks):
  root = write_npy(tmp_path / "a", *grid_coords(), chunk=5,
                   object_chunks=object_chunks)
  got = sl.load_panoramas(root, "tiny", allow_pickle=True)
  want = sl.load_panoramas(plain, "tiny")
  np.testing.assert_array_equal(got.images, want.images)
  np.testing.assert_array_equal(got.pos, want.pos)
  assert got.ids.tolist() == [str(k) for k in range(12)]
  assert got.meta["view"] == "view_512"


def test_converter_round_trips(tmp_path, npy):
  out = str(tmp_path / "out")
  assert sl.convert_to_plain(npy, out, allow_pickle=True) == 12
  assert sorted(os.listdir(out)) == ["images", "meta.json", "panoramas.csv",
                                     "trajectories.csv"]
  a = sl.load_panoramas(npy, "all", allow_pickle=True)
  b = sl.load_panoramas(out, "all")
  for name in ("images", "pos", "ids", "lat", "lng", "index"):
    np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
  with open(os.path.join(out, "images", "3.jpg"), "rb") as f:
    assert f.read() == jpeg(3)
  assert [t.tolist() for t in b.trajectories] == [[0, 1, 2], [8, 2]]
  with pytest.raises(DataError, match="already exists"):
    sl.convert_to_plain(npy, out, allow_pickle=True)
  assert [n for n in os.listdir(tmp_path) if n.startswith(".")] == []


# Geometry.


def test_subset_selection_by_bounding_box():
  x0, y0, _w, h = sl.SUBSETS["small"]
  points = [
      (x0 + 0.001, y0 + 0.5 * h),          # inside
      (x0, y0),                            # on the corner: inside
      (x0 - 1e-6, y0 + 0.5 * h),           # west of the box
      (x0 + 0.0035, y0 + 0.10 * h),        # bottom-right strip: removed
      (x0 + 0.0035, y0 + 0.90 * h),        # top-right strip: removed
      (x0 + 0.0035, y0 + 0.50 * h),        # right, middle: kept
      (x0 + 0.0025, y0 + 0.10 * h),        # bottom, left of the strip: kept
  ]
  lng, lat = np.array(points).T
  assert sl.select_subset(lng, lat, "small").tolist() == [0, 1, 5, 6]
  assert sl.select_subset(lng, lat, "all").tolist() == list(range(7))
  tiny = sl.SUBSETS["tiny"]
  assert sl.select_subset(np.array([tiny[0] + 1e-3, -73.99]),
                          np.array([tiny[1] + 1e-3, 40.73]),
                          "tiny").tolist() == [0]
  with pytest.raises(ValueError, match="unknown subset"):
    sl.select_subset(lng, lat, "huge")


def test_normalise_applies_latitude_correction():
  lng = np.array([-73.996, -73.996, -73.9962])
  lat = np.array([40.729, 40.7291, 40.729])
  pos, info = sl.normalise(lng, lat)
  tall = 1e-4 / 0.74  # 1.351e-4 lat-corrected, less than the 2e-4 of lng
  assert info["deg_per_unit"] == pytest.approx(2e-4)
  np.testing.assert_allclose(pos, [[1, 0], [1, tall / 2e-4], [0, 0]],
                             atol=1e-6)


def test_neighbours_use_lat_corrected_l1():
  # Raw latitude steps of 1e-4 are 1.351e-4 once corrected.
  lng = np.array([0.0, 0.0, 1e-4])
  lat = np.array([40.0, 40.0001, 40.0])
  assert [n.tolist() for n in sl.neighbour_lists(lng, lat, 1.3e-4)] == [
      [2], [], [0]]
  assert [n.tolist() for n in sl.neighbour_lists(lng, lat, 1.4e-4)] == [
      [1, 2], [0], [0]]
  # The diagonal is 2.351e-4 in L1.
  assert sl.neighbour_lists(lng, lat, 2.4e-4)[1].tolist() == [0, 2]


def line(n):
  return [np.array([j for j in (i - 1, i + 1) if 0 <= j < n])
          for i in range(n)]


def test_random_walks_hand_cases():
  trajs, stats = sl.random_walks(line(2), traj_len=10, coverage=1, seed=3)
  assert sorted(trajs[0].tolist()) == [0, 1] and len(trajs) == 1
  # Pairs along a path of 5: every trajectory is one edge; the odd node out
  # is an orphan that gets one neighbour.
  trajs, stats = sl.random_walks(line(5), traj_len=2, coverage=1, seed=0)
  assert all(len(t) == 2 and abs(t[0] - t[1]) == 1 for t in trajs)
  assert sum(len(t) for t in trajs) == 5 + stats["orphans_extended"]
  assert stats["orphans_extended"] >= 1
  # An isolated node is dropped in every pass.
  nbrs = line(3) + [np.array([], np.int64)]
  trajs, stats = sl.random_walks(nbrs, traj_len=10, coverage=3, seed=0)
  assert stats["orphans_dropped"] == 3
  assert all(3 not in t for t in trajs)
  with pytest.raises(ValueError):
    sl.random_walks(line(3), traj_len=1)


def test_random_walks_on_the_grid_cover_and_stay_contiguous():
  lat, lng = grid_coords()
  nbrs = sl.neighbour_lists(lng, lat, 1.5 * STEP)
  assert nbrs[7].tolist() == [1, 6, 8]  # 4-neighbours only
  coverage, traj_len = 3, 4
  trajs, stats = sl.random_walks(nbrs, traj_len=traj_len, coverage=coverage,
                                 seed=0)
  r, k = np.divmod(np.arange(12), COLS)
  for traj in trajs:
    assert 2 <= len(traj) <= traj_len
    assert len(set(traj.tolist())) == len(traj)
    steps = np.abs(np.diff(r[traj])) + np.abs(np.diff(k[traj]))
    assert np.all(steps == 1)
  visits = np.bincount(np.concatenate(trajs), minlength=12)
  assert visits.min() >= coverage
  assert visits.sum() == coverage * 12 + stats["orphans_extended"]
  again, _ = sl.random_walks(nbrs, traj_len=traj_len, coverage=coverage,
                             seed=0)
  assert all(np.array_equal(a, b) for a, b in zip(trajs, again))
  other, _ = sl.random_walks(nbrs, traj_len=traj_len, coverage=coverage,
                             seed=1)
  assert any(not np.array_equal(a, b) for a, b in zip(trajs, other))


def test_load_streetlearn_builds_a_trajectory_dataset(plain):
  ds = sl.load_streetlearn(plain, "tiny", seed=0, traj_len=5, coverage=2,
                           radius_deg=1.5 * STEP)
  pano = sl.load_panoramas(plain, "tiny")
  _, frame = sl.build_dataset(pano, seed=0, traj_len=5, coverage=2,
                              radius_deg=1.5 * STEP)
  np.testing.assert_array_equal(ds.obs, pano.images[frame])
  np.testing.assert_array_equal(ds.pos, pano.pos[frame])
  nxt = ds.next_index()
  has = nxt >= 0
  l1 = np.abs(ds.pos[nxt[has]] - ds.pos[has]).sum(axis=1)
  np.testing.assert_allclose(l1, 0.2, atol=1e-6)
  assert ds.obs.shape[1:] == (64, 64) and ds.t.max() <= 4
  meta = ds.meta
  assert meta["subset"] == "tiny" and meta["n_panoramas"] == 12
  assert meta["n_frames"] == ds.num_frames and meta["min_visits"] >= 2
  assert meta["radius"] == pytest.approx(0.3)
  assert all(not isinstance(v, list) or len(v) <= 4 for v in meta.values())
  json.dumps(meta)
  # The radius in node spacings (1e-4 here) gives the same walks.
  by_spacing = sl.load_streetlearn(plain, "tiny", seed=0, traj_len=5,
                                   coverage=2, radius_spacings=1.5)
  np.testing.assert_array_equal(by_spacing.traj_id, ds.traj_id)
  np.testing.assert_array_equal(by_spacing.pos, ds.pos)


def test_stored_trajectories_are_cut_to_the_subset(tmp_path):
  lat, lng = grid_coords()
  lat, lng = np.append(lat, 40.0), np.append(lng, -73.0)  # 12: outside tiny
  root = write_plain(tmp_path / "p", lat, lng, trajs=[[0, 1, 12, 2, 3, 4],
                                                      [5, 12]])
  ds = sl.load_streetlearn(root, "tiny", trajectories="stored")
  assert ds.traj_id.tolist() == [0, 0, 1, 1, 1]
  pano = sl.load_panoramas(root, "tiny")
  np.testing.assert_array_equal(ds.pos, pano.pos[[0, 1, 2, 3, 4]])


# Bad inputs: each names the offending file in a one-line message.


def _rewrite_csv(root, old, new):
  path = os.path.join(root, "panoramas.csv")
  with open(path) as f:
    text = f.read()
  with open(path, "w") as f:
    f.write(text.replace(old, new, 1))


def _set_field(root, pid, column, value):
  """Sets one field of panorama pid's row in panoramas.csv."""
  path = os.path.join(root, "panoramas.csv")
  with open(path) as f:
    lines = f.read().splitlines()
  col = lines[0].split(",").index(column)
  for n, line in enumerate(lines):
    fields = line.split(",")
    if fields[0] == pid:
      fields[col] = value
      lines[n] = ",".join(fields)
  with open(path, "w") as f:
    f.write("\n".join(lines) + "\n")


def _truncate(path):
  with open(path, "rb") as f:
    data = f.read()
  with open(path, "wb") as f:
    f.write(data[:len(data) // 2])


def _break(case, root):
  """Breaks the plain fixture; returns the path the error must start with."""
  images = os.path.join(root, "images")
  csv_path = os.path.join(root, "panoramas.csv")
  if case == "missing folder":
    return os.path.join(root, "nowhere"), os.path.join(root, "nowhere")
  if case == "missing images folder":
    os.rename(images, images + "_gone")
    return root, images
  if case == "missing image":
    os.remove(os.path.join(images, "p03.jpg"))
    return root, os.path.join(images, "p03.jpg")
  if case == "truncated jpeg":
    _truncate(os.path.join(images, "p04.jpg"))
    return root, os.path.join(images, "p04.jpg")
  if case == "not a jpeg":
    Image.new("RGB", (8, 8)).save(os.path.join(images, "p05.jpg"), "PNG")
    return root, os.path.join(images, "p05.jpg")
  if case == "missing column":
    _rewrite_csv(root, "id,lat,lng,heading", "id,lat,long,heading")
  elif case == "unparsable number":
    _set_field(root, "p02", "lat", "4o.7")
  elif case == "lat out of range":
    _set_field(root, "p02", "lat", "95.0")
  elif case == "lng out of range":
    _set_field(root, "p02", "lng", "-193.99")
  elif case == "nan":
    _set_field(root, "p02", "lat", "nan")
  elif case == "empty subset":
    return root, root
  return root, csv_path


BAD_PLAIN = ["missing folder", "missing images folder", "missing image",
             "truncated jpeg", "not a jpeg", "missing column",
             "unparsable number", "lat out of range", "lng out of range", "nan",
             "empty subset"]


@pytest.mark.parametrize("case", BAD_PLAIN)
def test_bad_plain_input_names_the_file(plain, case):
  root, path = _break(case, plain)
  subset = "large" if case == "empty subset" else "tiny"
  if case == "empty subset":
    lat, lng = grid_coords()
    sl.write_panoramas_csv(os.path.join(root, "panoramas.csv"),
                           [f"p{k:02d}" for k in range(12)], lat + 1, lng,
                           np.zeros(12))
  with pytest.raises(DataError) as info:
    sl.load_streetlearn(root, subset)
  message = str(info.value)
  assert message.startswith((path + ":", path + " "))
  assert "\n" not in message


BAD_NPY = ["truncated chunk", "corrupt jpeg in chunk", "coords out of range",
           "count mismatch", "lfs pointer", "bad trajectory"]


@pytest.mark.parametrize("case", BAD_NPY)
def test_bad_npy_input_names_the_file(tmp_path, case):
  lat, lng = grid_coords()
  blobs = [jpeg(k) for k in range(12)]
  trajs = None
  if case == "corrupt jpeg in chunk":
    blobs[6] = blobs[6][:40]
  if case == "coords out of range":
    lng = lng.copy()
    lng[4] = 200.0
  if case == "bad trajectory":
    trajs = [[0, 1], [3, 99]]
  root = write_npy(tmp_path / "a", lat, lng, blobs, chunk=5, trajs=trajs)
  view = os.path.join(root, "view_512")
  path = {"truncated chunk": os.path.join(view, "chunk_0001.npy"),
          "corrupt jpeg in chunk": os.path.join(view, "chunk_0001.npy[1]"),
          "coords out of range": os.path.join(root, "coords.npy"),
          "count mismatch": view,
          "lfs pointer": os.path.join(root, "coords.npy"),
          "bad trajectory": os.path.join(root, "trajs.npy")}[case]
  if case == "truncated chunk":
    _truncate(path)
  if case == "count mismatch":
    os.remove(os.path.join(view, "chunk_0002.npy"))
  if case == "lfs pointer":
    with open(path, "w") as f:
      f.write("version https://git-lfs.github.com/spec/v1\noid sha256:00\n")
  with pytest.raises(DataError) as info:
    sl.load_streetlearn(root, "tiny", allow_pickle=True)
  message = str(info.value)
  assert message.startswith(path), message
  assert "\n" not in message


# The convert binary.


def run_convert(*args):
  return subprocess.run(
      [sys.executable, "-m", "experiments.convert_streetlearn", *args],
      cwd=REPO_ROOT, capture_output=True, text=True, timeout=60, check=False)


def test_convert_binary(tmp_path):
  lat, lng = grid_coords()
  blobs = [jpeg(k) for k in range(12)]
  good = write_npy(tmp_path / "good", lat, lng, blobs)
  blobs[9] = blobs[9][:len(blobs[9]) // 2]
  bad = write_npy(tmp_path / "bad", lat, lng, blobs)
  before = sorted(os.listdir(tmp_path))
  for args, names in (([f"--src={bad}", "--allow_pickle"],
                       os.path.join(bad, "view_512", "chunk_0001.npy[4]")),
                      ([f"--src={good}"], os.path.join(good, "coords.npy"))):
    out = tmp_path / "out" / "converted"
    result = run_convert(*args, f"--out={out}")
    assert result.returncode == 1, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"error: {names}"), lines[0]
    assert sorted(os.listdir(tmp_path)) == before
  result = run_convert(f"--src={good}", f"--out={tmp_path / 'ok'}",
                       "--allow_pickle")
  assert result.returncode == 0, result.stderr
  assert sl.load_panoramas(tmp_path / "ok").meta["n_panoramas"] == 12


# The generated stand-in.


def test_generated_city_is_deterministic_without_rendering():
  a, b = city_gen.make_city("small", 0), city_gen.make_city("small", 0)
  np.testing.assert_array_equal(a.buildings, b.buildings)
  assert not np.array_equal(a.buildings,
                            city_gen.make_city("small", 1).buildings)
  assert len(a.xy) == 252 and len(a.edges) == 4 * 5 * 7 + 6 * 3 * 7
  gaps = np.linalg.norm(a.xy[a.edges[:, 0]] - a.xy[a.edges[:, 1]], axis=1)
  np.testing.assert_allclose(gaps, city_gen.SPACING_M)


def test_generator_tiny_writes_a_loadable_folder(tmp_path):
  out = str(tmp_path / "city")
  meta = city_gen.generate(out, size="tiny", seed=0)
  with open(os.path.join(out, "meta.json")) as f:
    assert json.load(f) == json.loads(json.dumps(meta))
  assert meta["n_panoramas"] == 48 and len(meta["edges"]) == 49
  assert meta["aliasing"]["fraction_far"] >= 0.3
  assert meta["node_spacing_deg"] == pytest.approx(1.2e-4, rel=0.03)
  with Image.open(os.path.join(out, "images", "00000.jpg")) as im:
    assert im.format == "JPEG" and im.size == (416, 208)
  ds = sl.load_streetlearn(out, "all", radius_spacings=1.5)
  assert ds.meta["n_panoramas"] == 48 and ds.meta["unvisited"] == 0
  assert ds.meta["node_spacing_deg"] == meta["node_spacing_deg"]
  # Steps of the walks are street-graph edges (one spacing apart).
  nxt = ds.next_index()
  has = nxt >= 0
  step = np.linalg.norm(ds.pos[nxt[has]] - ds.pos[has], axis=1)
  assert step.max() < 1.5 * ds.meta["node_spacing"]
  assert sorted(os.listdir(tmp_path)) == ["city"]
