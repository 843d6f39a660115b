"""Tests of data_gen: layouts, MuJoCo navigation rollouts and their images."""

import ctypes.util
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from data_gen import layouts
from data_gen import navigation
from data_gen import render
from p2v_jax.data.dataset import DataError, TrajectoryDataset

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHIPPED = ("open_room", "table", "c_maze", "four_rooms")
N_ROLLOUTS = 50
ROLLOUT_LEN = 10


@pytest.fixture(scope="module")
def small_datasets():
  """{layout name: (Layout, dataset of 50 x 10 frames with seed 0)}."""
  result = {}
  for name in SHIPPED:
    layout = layouts.load_layout(name)
    result[name] = (layout, navigation.generate(
        layout, n_rollouts=N_ROLLOUTS, rollout_len=ROLLOUT_LEN, seed=0))
  return result


def write_json(tmp_path, text, filename="layout.json"):
  path = tmp_path / filename
  path.write_text(text)
  return str(path)


# Layouts.


def test_shipped_layouts_are_known():
  assert set(SHIPPED) <= set(layouts.known_layouts())


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_layout_loads(name):
  layout = layouts.load_layout(name)
  assert layout.name == name
  assert layout.walls.dtype == np.float64
  assert layout.walls.ndim == 3 and layout.walls.shape[1:] == (2, 2)
  assert layout.source.endswith(f"{name}.json")
  assert layout.is_free(np.array([[0.2, 0.2]])).tolist() == [True]


def test_layout_loads_from_path():
  path = os.path.join(layouts.LAYOUT_DIR, "table.json")
  assert layouts.load_layout(path).walls.shape == (1, 2, 2)


def test_is_free_known_points():
  open_room = layouts.load_layout("open_room")
  table = layouts.load_layout("table")
  c_maze = layouts.load_layout("c_maze")
  origin = np.zeros((1, 2))
  assert open_room.is_free(origin).tolist() == [True]
  assert table.is_free(origin).tolist() == [False]
  assert c_maze.is_free(origin).tolist() == [False]
  # Agent box just touching the table (0.05 + 0.04) is free; overlapping not.
  assert table.is_free(np.array([[0.09, 0.0], [0.089, 0.0]])).tolist() == [
      True, False]
  # The c-maze is open to the east of its wall (x > 0.08 + 0.04).
  assert c_maze.is_free(np.array([[0.13, 0.0], [0.0, 0.1]])).tolist() == [
      True, True]
  # The agent must fit inside the interior: |x| <= 0.28 - 0.04.
  outside = np.array([[0.24, 0.0], [0.25, 0.0], [0.0, -0.27]])
  assert open_room.is_free(outside).tolist() == [True, False, False]


def test_sample_free_is_free_and_deterministic():
  layout = layouts.load_layout("c_maze")
  points = layout.sample_free(np.random.default_rng(3), 500)
  assert points.shape == (500, 2)
  assert layout.is_free(points).all()
  again = layout.sample_free(np.random.default_rng(3), 500)
  np.testing.assert_array_equal(points, again)


def test_unknown_layout_name():
  with pytest.raises(DataError, match="no_such_layout") as info:
    layouts.load_layout("no_such_layout")
  assert "c_maze" in str(info.value)  # Lists the known names.


def test_missing_layout_file(tmp_path):
  path = str(tmp_path / "absent.json")
  with pytest.raises(DataError, match="does not exist") as info:
    layouts.load_layout(path)
  assert path in str(info.value)


def test_bad_json(tmp_path):
  path = write_json(tmp_path, '{"walls": [\n  {"center": [0, 0],,}\n]}')
  with pytest.raises(DataError, match="line 2") as info:
    layouts.load_layout(path)
  assert path in str(info.value)
  assert "\n" not in str(info.value)


@pytest.mark.parametrize("spec, problem", [
    ({"name": "x"}, "missing key 'walls'"),
    ({"walls": [{"center": [0, 0]}]}, "missing \\['half_size'\\]"),
    ({"walls": [{"center": [0, "a"], "half_size": [0.1, 0.1]}]},
     "two numbers"),
    ({"walls": [{"center": [0, 0], "half_size": [-0.1, 0.1]}]}, "positive"),
    ({"walls": [{"center": [0.25, 0], "half_size": [0.1, 0.1]}]},
     "outside the arena"),
    ({"walls": {}}, "must be a list"),
    ([1, 2], "JSON object"),
])
def test_bad_schema(tmp_path, spec, problem):
  path = write_json(tmp_path, json.dumps(spec))
  with pytest.raises(DataError, match=problem) as info:
    layouts.load_layout(path)
  assert path in str(info.value)


def test_layout_without_free_space(tmp_path):
  spec = {"walls": [{"center": [0, 0], "half_size": [0.28, 0.28]}]}
  path = write_json(tmp_path, json.dumps(spec))
  with pytest.raises(DataError, match="no free space") as info:
    layouts.load_layout(path)
  assert path in str(info.value)


# Navigation data.


def test_mjcf_compiles_with_camera_and_walls():
  mujoco = pytest.importorskip("mujoco")
  model = mujoco.MjModel.from_xml_string(
      navigation.build_mjcf(layouts.load_layout("c_maze")))
  assert model.nq == 2 and model.nu == 2
  assert model.opt.timestep == navigation.TIMESTEP
  camera = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "top")
  assert camera >= 0
  assert (model.cam_projection[camera]
          == mujoco.mjtProjection.mjPROJ_ORTHOGRAPHIC)
  assert model.vis.quality.offsamples == 0
  assert model.nlight == 0  # Headlight ambient only: no shadows.
  assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "wall_0") >= 0


def test_action_set_order():
  assert navigation.ACTION_SET.tolist() == [
      [-0.5, -0.5], [-0.5, 0.0], [-0.5, 0.5], [0.0, -0.5], [0.0, 0.5],
      [0.5, -0.5], [0.5, 0.0], [0.5, 0.5]]


@pytest.mark.parametrize("name", SHIPPED)
def test_generate_shapes_and_layout(small_datasets, name):
  layout, dataset = small_datasets[name]
  n = N_ROLLOUTS * ROLLOUT_LEN
  assert dataset.obs.shape == (n, 2) and dataset.obs.dtype == np.float32
  assert dataset.pos.shape == (n, 2) and dataset.pos.dtype == np.float32
  assert dataset.traj_id.dtype == np.int32 and dataset.t.dtype == np.int32
  np.testing.assert_array_equal(
      dataset.traj_id, np.repeat(np.arange(N_ROLLOUTS), ROLLOUT_LEN))
  np.testing.assert_array_equal(
      dataset.t, np.tile(np.arange(ROLLOUT_LEN), N_ROLLOUTS))
  np.testing.assert_array_equal(dataset.obs, dataset.pos)
  meta = dataset.meta
  json.dumps(meta)  # JSON-serialisable.
  assert meta["source"] == "data_gen.navigation"
  assert meta["layout"] == name and meta["layout_source"] == layout.source
  assert meta["walls"] == layout.walls.tolist()
  assert (meta["frame_skip"], meta["timestep"]) == (10, 0.01)
  assert (meta["n_rollouts"], meta["rollout_len"]) == (N_ROLLOUTS,
                                                       ROLLOUT_LEN)
  assert len(meta["action_set"]) == 8


@pytest.mark.parametrize("name", SHIPPED)
def test_generate_stays_in_free_space(small_datasets, name):
  layout, dataset = small_datasets[name]
  starts = dataset.pos[dataset.t == 0]
  assert layout.is_free(starts, margin=-1e-6).all()
  assert layout.is_free(dataset.pos, margin=-0.005).all()


@pytest.mark.parametrize("name", SHIPPED)
def test_generate_step_size(small_datasets, name):
  _, dataset = small_datasets[name]
  pos = dataset.pos.reshape(N_ROLLOUTS, ROLLOUT_LEN, 2).astype(np.float64)
  moves = np.abs(np.diff(pos, axis=1)).reshape(-1)
  moving = moves[moves > 0.005]
  assert len(moving) > 0.5 * len(moves)
  assert 0.015 <= moving.mean() <= 0.035
  assert 0.015 <= dataset.meta["step_size_mean"] <= 0.035


def test_generate_is_deterministic(small_datasets):
  layout, dataset = small_datasets["c_maze"]
  again = navigation.generate(layout, n_rollouts=N_ROLLOUTS,
                              rollout_len=ROLLOUT_LEN, seed=0)
  for key in ("obs", "traj_id", "t", "pos"):
    assert getattr(dataset, key).tobytes() == getattr(again, key).tobytes()
  other = navigation.generate(layout, n_rollouts=N_ROLLOUTS,
                              rollout_len=ROLLOUT_LEN, seed=1)
  assert not np.array_equal(dataset.obs, other.obs)


def test_walls_stop_the_agent():
  mujoco = pytest.importorskip("mujoco")
  layout = layouts.load_layout("c_maze")
  model = mujoco.MjModel.from_xml_string(navigation.build_mjcf(layout))
  data = mujoco.MjData(model)
  # Push south into the top face of the c-maze wall (agent stops at y=0.09)
  # and east into the border (agent stops at x=0.24), 20 steps each.
  south = navigation.simulate(model, data, np.array([-0.1, 0.2]),
                              np.full(20, 3))
  assert abs(south[-1, 1] - 0.09) < 0.005 and south[:, 1].min() > 0.085
  east = navigation.simulate(model, data, np.array([0.0, 0.2]),
                             np.full(20, 6))
  assert abs(east[-1, 0] - 0.24) < 0.005 and east[:, 0].max() < 0.245


def test_generate_rejects_unknown_obs():
  layout = layouts.load_layout("open_room")
  with pytest.raises(ValueError, match="obs='pixels'"):
    navigation.generate(layout, n_rollouts=2, obs="pixels")
  with pytest.raises(ValueError, match="image_size"):
    navigation.generate(layout, n_rollouts=2, obs="image", image_size=0)


# Image observations.

IMAGE_SIZE = 64


@pytest.fixture(scope="module")
def image_dataset():
  """(c_maze Layout, image dataset of 20 x 5 frames with seed 3)."""
  layout = layouts.load_layout("c_maze")
  return layout, navigation.generate(layout, n_rollouts=20, rollout_len=5,
                                     seed=3, obs="image")


def agent_centroid(frames):
  """float [M, 2] (row, col) centroid of the brightest pixels of each frame."""
  centroids = []
  for frame in frames:
    rows, cols = np.nonzero(frame == navigation.AGENT_LEVEL)
    assert len(rows) > 0, "no agent pixels"
    centroids.append((rows.mean(), cols.mean()))
  return np.array(centroids)


def region_mask(box, image_size=IMAGE_SIZE, inset=0.0):
  """bool [S, S]: pixels whose centre lies inside box = (center, half)."""
  (cx, cy), (hx, hy) = box
  grid = np.stack(np.meshgrid(np.arange(image_size), np.arange(image_size),
                              indexing="ij"), axis=-1).reshape(-1, 2)
  x, y = navigation.pixel_to_world(grid, image_size).T
  inside = ((np.abs(x - cx) < hx - inset) & (np.abs(y - cy) < hy - inset))
  return inside.reshape(image_size, image_size)


def test_image_obs_shapes_and_meta(image_dataset, tmp_path):
  _, dataset = image_dataset
  assert dataset.is_image
  assert dataset.obs.shape == (100, IMAGE_SIZE, IMAGE_SIZE)
  assert dataset.obs.dtype == np.uint8
  assert dataset.pos.shape == (100, 2) and dataset.pos.dtype == np.float32
  meta = dataset.meta
  json.dumps(meta)
  assert meta["obs"] == "image" and meta["image_size"] == IMAGE_SIZE
  assert meta["camera"] == "top" and meta["render_fps"] > 0
  assert set(np.unique(dataset.obs)) <= {
      0, navigation.FLOOR_LEVEL, navigation.WALL_LEVEL,
      navigation.AGENT_LEVEL}
  dataset.save(tmp_path / "images.npz")
  loaded = TrajectoryDataset.load(tmp_path / "images.npz")
  assert loaded.obs.tobytes() == dataset.obs.tobytes()


def test_image_obs_deterministic_and_same_rollouts_as_state(image_dataset):
  layout, dataset = image_dataset
  again = navigation.generate(layout, n_rollouts=20, rollout_len=5, seed=3,
                              obs="image")
  assert again.obs.tobytes() == dataset.obs.tobytes()
  states = navigation.generate(layout, n_rollouts=20, rollout_len=5, seed=3)
  for key in ("pos", "traj_id", "t"):
    assert getattr(states, key).tobytes() == getattr(dataset, key).tobytes()
  # The frames are a function of the stored positions alone.
  redrawn = navigation.render_positions(layout, dataset.pos)
  assert redrawn.tobytes() == dataset.obs.tobytes()
  # And the agent is where pos says.
  np.testing.assert_allclose(agent_centroid(dataset.obs),
                             navigation.world_to_pixel(dataset.pos),
                             atol=0.6)


def test_agent_moves_the_right_pixels():
  layout = layouts.load_layout("open_room")
  positions = np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.1], [-0.2, -0.15]])
  frames = navigation.render_positions(layout, positions)
  assert frames.shape == (4, IMAGE_SIZE, IMAGE_SIZE)
  centroids = agent_centroid(frames)
  per_px = 2 * navigation.CAMERA_VIEW_HALF / IMAGE_SIZE  # 0.01
  expected_shift = 0.1 / per_px  # 10 pixels
  # x right: the column grows, the row stays.
  d_row, d_col = centroids[1] - centroids[0]
  assert abs(d_col - expected_shift) <= 1.0 and abs(d_row) <= 0.5
  # y up: the row shrinks, the column stays.
  d_row, d_col = centroids[2] - centroids[0]
  assert abs(d_row + expected_shift) <= 1.0 and abs(d_col) <= 0.5
  # The centre of the arena is the centre of the frame.
  np.testing.assert_allclose(centroids[0], [31.5, 31.5], atol=0.6)
  np.testing.assert_allclose(centroids, navigation.world_to_pixel(positions),
                             atol=0.6)
  # The agent is 0.08 wide: about 8 x 8 pixels, drawn in one flat level.
  for frame in frames:
    assert abs(np.sum(frame == navigation.AGENT_LEVEL) - 64) <= 16


def test_walls_appear_where_the_layout_says():
  c_maze = layouts.load_layout("c_maze")
  open_room = layouts.load_layout("open_room")
  agent = np.array([[0.15, 0.2]])  # Free in both layouts.
  maze_frame = navigation.render_positions(c_maze, agent)[0]
  room_frame = navigation.render_positions(open_room, agent)[0]
  quarter_px = 0.25 * 2 * navigation.CAMERA_VIEW_HALF / IMAGE_SIZE
  inner = region_mask(c_maze.walls[0], inset=quarter_px)
  assert inner.sum() == 36 * 10  # 0.36 x 0.10 at 0.01 per pixel.
  assert np.all(maze_frame[inner] == navigation.WALL_LEVEL)
  assert np.all(room_frame[inner] == navigation.FLOOR_LEVEL)
  # Nothing else differs (allowing the wall's outline pixels).
  outline = region_mask(c_maze.walls[0], inset=-0.01)
  np.testing.assert_array_equal(maze_frame[~outline], room_frame[~outline])
  # The whole arena is in view: interior floor, the border walls on all four
  # sides, black outside them.
  half = layouts.ARENA_HALF
  interior = region_mask(((0, 0), (half, half)), inset=quarter_px)
  ring = 2 * navigation.BORDER_HALF_THICKNESS
  arena = region_mask(((0, 0), (half + ring, half + ring)), inset=quarter_px)
  border = arena & ~region_mask(((0, 0), (half, half)), inset=-quarter_px)
  agent_px = room_frame == navigation.AGENT_LEVEL
  assert np.all(room_frame[interior & ~agent_px] == navigation.FLOOR_LEVEL)
  assert np.all(room_frame[border] == navigation.WALL_LEVEL)
  middle = IMAGE_SIZE // 2
  for side in (border[middle, :8], border[middle, -8:], border[:8, middle],
               border[-8:, middle]):
    assert side.sum() == 2  # 0.02 thick.
  outside = ~region_mask(((0, 0), (half + ring, half + ring)),
                         inset=-quarter_px)
  assert outside.any() and np.all(room_frame[outside] == 0)


def test_render_positions_validates_and_sizes():
  layout = layouts.load_layout("table")
  with pytest.raises(ValueError, match="positions"):
    navigation.render_positions(layout, np.zeros((3, 3)))
  with pytest.raises(ValueError, match="image_size"):
    navigation.render_positions(layout, np.zeros((1, 2)), image_size=0)
  assert navigation.render_positions(layout, np.zeros((0, 2))).shape == (
      0, IMAGE_SIZE, IMAGE_SIZE)
  big = navigation.render_positions(layout, np.array([[0.2, 0.2]]),
                                    image_size=300)
  assert big.shape == (1, 300, 300)


def test_world_to_pixel_round_trip():
  points = np.array([[0.0, 0.0], [-0.32, 0.32], [0.1, -0.25]])
  pixels = navigation.world_to_pixel(points, 64)
  np.testing.assert_allclose(pixels[1], [-0.5, -0.5])
  np.testing.assert_allclose(navigation.pixel_to_world(pixels, 64), points,
                             atol=1e-12)


def test_render_failure_is_one_line(monkeypatch):
  mujoco = pytest.importorskip("mujoco")

  def broken_renderer(*args, **kwargs):
    del args, kwargs
    raise RuntimeError("eglInitialize failed:\n  no display")

  monkeypatch.setattr(mujoco, "Renderer", broken_renderer)
  with pytest.raises(render.RenderError) as info:
    navigation.render_positions(layouts.load_layout("table"),
                                np.zeros((1, 2)))
  message = str(info.value)
  assert "\n" not in message and "eglInitialize failed" in message
  for package in ("libegl1", "libegl-mesa0", "libgl1-mesa-dri",
                  "libopengl0", "libosmesa6"):
    assert package in message


# The binary.


def run_binary(*args):
  return subprocess.run(
      [sys.executable, "-m", "data_gen.navigation", *args], cwd=REPO_ROOT,
      capture_output=True, text=True, timeout=60, check=False)


def test_binary_writes_loadable_file(tmp_path):
  out = tmp_path / "nav.npz"
  result = run_binary("--layout=table", "--obs=state", f"--out={out}",
                      "--n_rollouts=20", "--rollout_len=5", "--seed=2")
  assert result.returncode == 0, result.stderr
  assert "N=100" in result.stdout
  dataset = TrajectoryDataset.load(out)
  assert dataset.num_frames == 100
  assert dataset.meta["layout"] == "table" and dataset.meta["seed"] == 2


def test_binary_writes_images(tmp_path):
  out = tmp_path / "nav.npz"
  result = run_binary("--layout=c_maze", "--obs=image", f"--out={out}",
                      "--n_rollouts=10", "--rollout_len=5",
                      "--image_size=32")
  assert result.returncode == 0, result.stderr
  assert "N=50" in result.stdout and "images/s" in result.stdout
  assert "physics" in result.stdout
  dataset = TrajectoryDataset.load(out)
  assert dataset.obs.shape == (50, 32, 32) and dataset.obs.dtype == np.uint8
  assert dataset.meta["obs"] == "image" and dataset.meta["image_size"] == 32
  assert dataset.meta["camera"] == "top" and dataset.meta["render_fps"] > 0


def test_binary_names_packages_when_gl_is_missing(tmp_path):
  if ctypes.util.find_library("OSMesa"):
    pytest.skip("OSMesa is installed, so MUJOCO_GL=osmesa would work")
  out = tmp_path / "nav.npz"
  result = subprocess.run(
      [sys.executable, "-m", "data_gen.navigation", "--obs=image",
       f"--out={out}", "--n_rollouts=2"], cwd=REPO_ROOT,
      capture_output=True, text=True, timeout=60, check=False,
      env=dict(os.environ, MUJOCO_GL="osmesa"))
  assert result.returncode != 0
  last = result.stderr.strip().splitlines()[-1]
  assert "MUJOCO_GL='osmesa'" in last and "libosmesa6" in last
  assert "libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0" in last
  assert not out.exists()


@pytest.mark.parametrize("args, message", [
    (("--layout=no_such_layout",), "no_such_layout"),
    (("--layout=c_maze", "--obs=image", "--image_size=0"), "image_size"),
    (("--obs=pixels",), "obs='pixels'"),
])
def test_binary_fails_cleanly(tmp_path, args, message):
  out = tmp_path / "nav.npz"
  result = run_binary(*args, f"--out={out}", "--n_rollouts=5")
  assert result.returncode == 1
  lines = result.stderr.strip().splitlines()
  assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
  assert message in lines[0]
  assert not out.exists()
  assert not list(tmp_path.iterdir())
