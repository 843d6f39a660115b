"""data_gen.ogbench_pixels: OGBench PointMaze pixel frames and datasets;
data_gen.ogbench_pixels_compare's CLI."""

import os
import re
import subprocess
import sys

import numpy as np
import pytest

from data_gen import render  # noqa: F401  sets MUJOCO_GL before mujoco
from data_gen import ogbench_pixels

NAME = "pointmaze-medium-navigate-v0"
REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# Free cells of the medium maze: (i, j) -> xy = (4 j - 4, 4 i - 4).
FREE_XY = np.array([[0.3, 0.2], [4.5, 8.0], [12.2, 12.4], [20.1, 20.3],
                    [1.0, 16.5], [8.0, 20.0], [16.4, 4.2]])


@pytest.fixture(scope="module")
def renderer():
  with ogbench_pixels.PixelRenderer(NAME) as r:
    yield r


def test_frames_are_deterministic_rgb(renderer):
  a = renderer.render(FREE_XY)
  b = renderer.render(FREE_XY[::-1])[::-1]
  assert a.shape == (len(FREE_XY), 64, 64, 3) and a.dtype == np.uint8
  assert a.tobytes() == b.tobytes()
  assert renderer.render(np.zeros((0, 2))).shape == (0, 64, 64, 3)
  # Position is visible: different cells, different floors.
  assert len({frame.tobytes() for frame in a}) == len(FREE_XY)
  with pytest.raises(ValueError, match="xy must be"):
    renderer.render(np.zeros((2, 3)))


def _centroid(mask):
  return np.argwhere(mask).mean(axis=0)


def test_moving_the_ball_changes_pixels_only_where_it_was_and_went(
    renderer):
  here, there = np.array([4.0, 8.0]), np.array([6.0, 8.0])  # only x moves
  empty, a, b = renderer.render(np.array([ogbench_pixels._OFF_VIEW_XY,
                                          here, there]))
  pixel_a, pixel_b = renderer.ball_pixel(np.stack([here, there]))
  # The camera looks straight down, +x to the right of the image.
  assert pixel_b[1] - pixel_a[1] > 3 and abs(pixel_b[0] - pixel_a[0]) < 0.1

  ball_a = ogbench_pixels.changed_pixels(a, empty)
  ball_b = ogbench_pixels.changed_pixels(b, empty)
  for mask, pixel in ((ball_a, pixel_a), (ball_b, pixel_b)):
    assert 4 <= mask.sum() <= 30
    np.testing.assert_allclose(_centroid(mask), pixel, atol=1.0)
  shift = _centroid(ball_b) - _centroid(ball_a)
  np.testing.assert_allclose(shift, pixel_b - pixel_a, atol=0.5)

  moved = ogbench_pixels.changed_pixels(a, b)
  assert 4 <= moved.sum() <= 60
  rows, columns = np.nonzero(moved)
  near = np.minimum(np.hypot(rows - pixel_a[0], columns - pixel_a[1]),
                    np.hypot(rows - pixel_b[0], columns - pixel_b[1]))
  assert near.max() <= 3.0


def _source(path, lengths, rng, drop=()):
  """A tiny OGBench-format state dataset: episodes of these lengths."""
  total = sum(lengths)
  qpos = FREE_XY[rng.integers(len(FREE_XY), size=total)] + rng.uniform(
      -0.5, 0.5, size=(total, 2))
  terminals = np.zeros(total, bool)
  terminals[np.cumsum(lengths) - 1] = True
  arrays = dict(observations=qpos.astype(np.float32),
                actions=rng.uniform(-1, 1, (total, 2)).astype(np.float32),
                terminals=terminals, qpos=qpos.astype(np.float32),
                qvel=np.zeros((total, 2), np.float32))
  np.savez(path, **{k: v for k, v in arrays.items() if k not in drop})
  return arrays


def test_dataset_writer_keeps_every_stride_th_frame_rendered_by_the_renderer(
    tmp_path):
  src, out = str(tmp_path / "src.npz"), str(tmp_path / "pixels.npz")
  arrays = _source(src, [7, 5], np.random.default_rng(0))
  summary = ogbench_pixels.write_pixel_dataset(src, out, 3, dataset=NAME,
                                               progress=False)
  assert summary["frames"] == 5
  with np.load(out, allow_pickle=False) as f:
    written = {key: f[key] for key in f.files}
  assert sorted(written) == ["actions", "frame_index", "observations",
                             "qpos", "stride", "terminals"]
  keep = np.array([0, 3, 6, 7, 10])  # steps 0, 3, 6 and 0, 3
  np.testing.assert_array_equal(written["frame_index"], keep)
  assert written["frame_index"].dtype == np.int64
  np.testing.assert_array_equal(written["terminals"],
                                [False, False, True, False, True])
  assert written["terminals"].dtype == bool
  np.testing.assert_array_equal(written["qpos"], arrays["qpos"][keep])
  np.testing.assert_array_equal(written["actions"], arrays["actions"][keep])
  assert written["actions"].dtype == np.float32
  assert written["stride"].shape == () and int(written["stride"]) == 3
  frames = written["observations"]
  assert frames.shape == (5, 64, 64, 3) and frames.dtype == np.uint8
  # One renderer for dataset and evaluation frames: the same bytes.
  again = ogbench_pixels.render_positions(NAME, written["qpos"])
  assert frames.tobytes() == again.tobytes()


@pytest.mark.parametrize("fault, message", [
    ("no terminals", "missing"),
    ("no file", "no such file"),
    ("qpos [T, 3]", "qpos must be"),
])
def test_bad_input_raises_naming_the_file_and_writes_nothing(
    tmp_path, fault, message):
  src, out = str(tmp_path / "src.npz"), str(tmp_path / "pixels.npz")
  rng = np.random.default_rng(0)
  if fault == "no terminals":
    _source(src, [4, 4], rng, drop=("terminals",))
  elif fault == "qpos [T, 3]":
    arrays = _source(src, [4, 4], rng)
    np.savez(src, **dict(arrays, qpos=np.zeros((8, 3), np.float32)))
  before = sorted(os.listdir(tmp_path))
  with pytest.raises(ValueError, match=re.escape(src)) as raised:
    ogbench_pixels.write_pixel_dataset(src, out, 2, dataset=NAME,
                                       progress=False)
  assert message in str(raised.value) and "\n" not in str(raised.value)
  assert not os.path.exists(out)
  assert sorted(os.listdir(tmp_path)) == before


def test_cli_error_is_one_line_and_exit_1(tmp_path):
  src = str(tmp_path / "src.npz")
  _source(src, [4], np.random.default_rng(0), drop=("terminals",))
  run = subprocess.run(
      [sys.executable, "-m", "data_gen.ogbench_pixels", f"--dataset={NAME}",
       f"--src={src}", f"--out={tmp_path / 'out.npz'}"],
      cwd=REPO_ROOT, capture_output=True, text=True, timeout=120,
      check=False)
  assert run.returncode == 1
  lines = run.stderr.strip().splitlines()
  assert len(lines) == 1 and lines[0].startswith("error: ") and src in lines[0]
  assert not os.path.exists(tmp_path / "out.npz")


def test_compare_cli_without_out_is_one_line_error_and_exit_1():
  run = subprocess.run(
      [sys.executable, "-m", "data_gen.ogbench_pixels_compare"],
      cwd=REPO_ROOT, capture_output=True, text=True, timeout=120,
      check=False)
  assert run.returncode == 1
  lines = run.stderr.strip().splitlines()
  assert len(lines) == 1 and lines[0].startswith("error: ")
  assert "--out" in lines[0]


def test_pixel_observations_read_the_rendered_ball(renderer):
  from data_gen import ogbench_maze  # pylint: disable=import-outside-toplevel
  from p2v_jax.data import pixel_keypoints  # pylint: disable=import-outside-toplevel
  empty = renderer.render(np.array([ogbench_pixels._OFF_VIEW_XY]))[0]
  env = ogbench_pixels.PixelObservations(
      ogbench_maze.make_env(NAME), renderer,
      pixel_keypoints.ForegroundKeypoints(empty))
  ob, info = env.reset(seed=0, options=dict(task_id=1))
  u = env.unwrapped
  here = lambda xy: renderer.ball_pixel(np.asarray(xy)[None])[0]
  assert ob.shape == (2,) and ob.dtype == np.float32
  np.testing.assert_allclose(ob, here(u.get_xy()), atol=1.0)
  np.testing.assert_allclose(info["goal"], here(u.cur_goal_xy), atol=1.0)
  start = ob
  for _ in range(5):
    ob, _, terminated, truncated, _ = env.step(np.array([1.0, 0.0]))
  assert not (terminated or truncated)
  np.testing.assert_allclose(ob, here(u.get_xy()), atol=1.0)
  assert ob[1] - start[1] > 1.0  # +x is to the right of the image
  env.close()
