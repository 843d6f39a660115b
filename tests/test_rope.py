"""Tests of the rope loaders, the converter binary and the rope generator.

Every real-data fixture is built here in tmp_path (the rope release has no
licence and is never downloaded).
"""

import os
import subprocess
import sys

import numpy as np
from PIL import Image
import pytest

from p2v_jax.data import rope
from p2v_jax.data.dataset import DataError, TrajectoryDataset

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Release fixture: run_2 (natural order before run_10) has PNGs named out of
# lexicographic order and a break after its third frame; run_10 has JPEGs of
# another size and one trajectory.
RUN_A_LEVELS = {"img_0.png": 10, "img_1.png": 40, "img_2.png": 70,
                "img_10.png": 130, "img_3.png": 100}  # frame order 0,1,2,3,10
RUN_A_FLAGS = [1, 1, 0, 1, 1]
RUN_B_FRAMES = 3


def write_png(path, level, size=(96, 96)):
  Image.fromarray(np.full(size[::-1], level, np.uint8)).save(path)


def write_actions(folder, flags, extra_columns=4):
  actions = np.zeros((len(flags), extra_columns + 1), np.float32)
  actions[:, -1] = flags
  np.save(os.path.join(folder, "actions.npy"), actions)


@pytest.fixture
def release(tmp_path):
  """A root with two runs; returns its path."""
  root = tmp_path / "rope_release"
  run_a, run_b = root / "run_2", root / "run_10"
  run_a.mkdir(parents=True)
  run_b.mkdir()
  (root / "notes.txt").write_text("not a run")
  (root / "empty_dir").mkdir()
  for name, level in RUN_A_LEVELS.items():
    write_png(run_a / name, level)
  write_actions(run_a, RUN_A_FLAGS)
  rng = np.random.default_rng(0)
  for k in range(RUN_B_FRAMES):
    rgb = rng.integers(0, 256, size=(60, 80, 3), dtype=np.uint8)
    Image.fromarray(rgb).save(run_b / f"frame{k:04d}.jpg", quality=90)
  write_actions(run_b, [1] * RUN_B_FRAMES)
  return str(root)


def legacy_trajectories():
  rng = np.random.default_rng(1)
  return [rng.integers(0, 256, size=(n, 64, 64, 1), dtype=np.uint8)
          for n in (4, 0, 2)]


def write_legacy(path, trajectories):
  array = np.empty(len(trajectories), dtype=object)
  for k, traj in enumerate(trajectories):
    array[k] = traj
  np.save(path, array, allow_pickle=True)
  return str(path)


def error_of(fn, *args, **kwargs):
  with pytest.raises(DataError) as info:
    fn(*args, **kwargs)
  message = str(info.value)
  assert "\n" not in message
  return message


# Release layout.


def test_release_loads(release):
  ds = rope.load_release(release)
  assert ds.obs.dtype == np.uint8 and ds.obs.shape == (8, 64, 64)
  assert ds.traj_id.dtype == np.int32 and ds.t.dtype == np.int32
  assert ds.traj_id.tolist() == [0, 0, 0, 1, 1, 2, 2, 2]
  assert ds.t.tolist() == [0, 1, 2, 0, 1, 0, 1, 2]
  assert ds.pos is None and ds.segments is None
  # Natural order of names: img_3 (100) comes before img_10 (130).
  assert ds.obs[:5, 32, 32].tolist() == [10, 40, 70, 100, 130]
  assert ds.meta["runs"] == ["run_2", "run_10"]
  assert ds.meta["source"] == "rope_release"


def test_release_image_size(release):
  assert rope.load_release(release, image_size=32).obs.shape == (8, 32, 32)


def test_release_last_flag_of_a_run_is_ignored(release):
  write_actions(os.path.join(release, "run_2"), [1, 1, 0, 1, 0])
  assert rope.load_release(release).traj_id.tolist() == [0, 0, 0, 1, 1, 2, 2,
                                                          2]


def test_release_missing_folder(tmp_path):
  missing = str(tmp_path / "nope")
  assert error_of(rope.load_release, missing).startswith(missing)


def test_release_no_runs(tmp_path):
  (tmp_path / "just_a_file.txt").write_text("x")
  (tmp_path / "empty").mkdir()
  message = error_of(rope.load_release, str(tmp_path))
  assert message.startswith(str(tmp_path)) and "no run folders" in message


@pytest.mark.parametrize("damage", ["garbage", "truncated"])
def test_release_bad_image(release, damage):
  path = os.path.join(release, "run_2", "img_1.png")
  with open(path, "rb") as f:
    data = f.read()
  with open(path, "wb") as f:
    f.write(b"not an image at all" if damage == "garbage"
            else data[:len(data) // 2])
  message = error_of(rope.load_release, release)
  assert message.startswith(path)


def test_release_truncated_jpeg(release):
  path = os.path.join(release, "run_10", "frame0001.jpg")
  with open(path, "rb") as f:
    data = f.read()
  with open(path, "wb") as f:
    f.write(data[:len(data) // 2])
  assert error_of(rope.load_release, release).startswith(path)


@pytest.mark.parametrize("actions", [
    np.ones((4, 5), np.float32),  # one row short
    np.ones(5, np.float32),  # 1-D
    np.array([["a"]] * 5),  # strings
    np.full((5, 5), 0.5, np.float32),  # flag not 0/1
    np.array([None] * 5, dtype=object),  # pickled
])
def test_release_bad_actions(release, actions):
  path = os.path.join(release, "run_2", "actions.npy")
  np.save(path, actions, allow_pickle=True)
  assert error_of(rope.load_release, release).startswith(path)


def test_release_missing_actions(release):
  path = os.path.join(release, "run_10", "actions.npy")
  os.remove(path)
  assert error_of(rope.load_release, release).startswith(path)


def test_release_empty_result(tmp_path):
  run = tmp_path / "run_0"
  run.mkdir()
  np.save(run / "actions.npy", np.zeros((0, 5), np.float32))
  message = error_of(rope.load_release, str(tmp_path))
  assert message.startswith(str(tmp_path)) and "empty" in message


# Legacy object array.


def test_legacy_refuses_pickle_without_opt_in(tmp_path):
  path = write_legacy(tmp_path / "new_rope.npy", legacy_trajectories())
  message = error_of(rope.load_legacy_npy, path)
  assert message.startswith(path)
  assert "pickled object array" in message
  assert "arbitrary code" in message and "allow_pickle" in message


def test_legacy_loads_with_opt_in(tmp_path):
  trajectories = legacy_trajectories()
  path = write_legacy(tmp_path / "new_rope.npy", trajectories)
  ds = rope.load_legacy_npy(path, allow_pickle=True)
  assert ds.obs.dtype == np.uint8 and ds.obs.shape == (6, 64, 64)
  assert ds.traj_id.tolist() == [0, 0, 0, 0, 1, 1]
  assert ds.t.tolist() == [0, 1, 2, 3, 0, 1]
  np.testing.assert_array_equal(ds.obs[4:], trajectories[2][..., 0])
  assert ds.pos is None


def test_legacy_plain_array_needs_no_pickle(tmp_path):
  path = str(tmp_path / "plain.npy")
  np.save(path, np.zeros((2, 3, 64, 64, 1), np.uint8))
  ds = rope.load_legacy_npy(path)
  assert ds.obs.shape == (6, 64, 64)
  assert ds.traj_id.tolist() == [0] * 3 + [1] * 3


@pytest.mark.parametrize("trajectories", [
    [np.zeros((3, 64, 64, 1), np.float32)],  # dtype
    [np.zeros((3, 64, 64, 3), np.uint8)],  # channels
    [np.zeros((3, 64, 64, 1), np.uint8), np.zeros((2, 32, 32, 1), np.uint8)],
    [np.zeros((0, 64, 64, 1), np.uint8)],  # empty result
    ["not an array"],
])
def test_legacy_bad_content(tmp_path, trajectories):
  path = write_legacy(tmp_path / "bad.npy", trajectories)
  assert error_of(rope.load_legacy_npy, path,
                  allow_pickle=True).startswith(path)


def test_legacy_bad_files(tmp_path):
  missing = str(tmp_path / "missing.npy")
  assert error_of(rope.load_legacy_npy, missing).startswith(missing)
  garbage = tmp_path / "garbage.npy"
  garbage.write_bytes(b"\x00 definitely not numpy")
  assert error_of(rope.load_legacy_npy, str(garbage)).startswith(str(garbage))
  truncated = tmp_path / "truncated.npy"
  np.save(truncated, np.zeros((2, 3, 64, 64, 1), np.uint8))
  truncated.write_bytes(truncated.read_bytes()[:5000])
  assert error_of(rope.load_legacy_npy,
                  str(truncated)).startswith(str(truncated))
  pickled = write_legacy(tmp_path / "p.npy", legacy_trajectories())
  cut = tmp_path / "cut.npy"
  with open(pickled, "rb") as f:
    cut.write_bytes(f.read()[:3000])
  assert error_of(rope.load_legacy_npy, str(cut),
                  allow_pickle=True).startswith(str(cut))
  wrong_shape = str(tmp_path / "four_d.npy")
  np.save(wrong_shape, np.zeros((3, 64, 64, 1), np.uint8))
  assert error_of(rope.load_legacy_npy, wrong_shape).startswith(wrong_shape)


def test_convert_round_trip(tmp_path, release):
  legacy = write_legacy(tmp_path / "new_rope.npy", legacy_trajectories())
  out = tmp_path / "legacy.npz"
  written = rope.convert_legacy(legacy, out, allow_pickle=True)
  loaded = TrajectoryDataset.load(out)
  for key in ("obs", "traj_id", "t"):
    np.testing.assert_array_equal(getattr(loaded, key), getattr(written, key))
  assert loaded.meta["source"] == "rope_legacy_npy"
  out = tmp_path / "release.npz"
  written = rope.convert(release, out)
  np.testing.assert_array_equal(TrajectoryDataset.load(out).obs, written.obs)
  with pytest.raises(DataError):
    rope.convert_legacy(legacy, tmp_path / "never.npz")
  assert not (tmp_path / "never.npz").exists()
  message = error_of(rope.convert, legacy, tmp_path, allow_pickle=True)
  assert message.startswith(str(tmp_path)) and "folder" in message


# The converter binary.


def run_convert(*args):
  return subprocess.run(
      [sys.executable, "-m", "experiments.convert_rope", *args],
      cwd=REPO_ROOT, capture_output=True, text=True, timeout=120, check=False)


def test_convert_binary(tmp_path):
  legacy = write_legacy(tmp_path / "new_rope.npy", legacy_trajectories())
  out = tmp_path / "out" / "rope.npz"
  refused = run_convert(f"--src={legacy}", f"--out={out}")
  lines = refused.stderr.strip().splitlines()
  assert refused.returncode == 1 and len(lines) == 1, refused.stderr
  assert lines[0].startswith(f"error: {legacy}") and "allow_pickle" in lines[0]
  missing = tmp_path / "no_such_dir"
  failed = run_convert(f"--src={missing}", f"--out={out}", "--layout=release")
  lines = failed.stderr.strip().splitlines()
  assert failed.returncode == 1 and len(lines) == 1, failed.stderr
  assert lines[0].startswith(f"error: {missing}")
  assert not out.exists() and not any(
      p.is_file() for p in tmp_path.rglob("*") if "out" in p.parts)
  done = run_convert(f"--src={legacy}", f"--out={out}", "--allow_pickle",
                     "--layout=legacy_npy")
  assert done.returncode == 0, done.stderr
  assert TrajectoryDataset.load(out).obs.shape == (6, 64, 64)


# The generator.


@pytest.fixture(scope="module")
def generated():
  data_gen_rope = pytest.importorskip("data_gen.rope")
  return data_gen_rope, data_gen_rope.generate(
      n_trajectories=2, trajectory_len=8, seed=0)


def test_generator_shapes(generated):
  gen, ds = generated
  assert ds.obs.dtype == np.uint8 and ds.obs.shape == (16, 64, 64)
  n_segments = ds.segments.shape[1]
  assert n_segments >= 20 and ds.segments.shape == (16, n_segments, 2)
  assert ds.segments.dtype == np.float32 and ds.pos.dtype == np.float32
  np.testing.assert_allclose(ds.pos, ds.segments.mean(axis=1), atol=1e-6)
  assert ds.traj_id.tolist() == [0] * 8 + [1] * 8
  assert ds.t.tolist() == list(range(8)) * 2
  assert ds.meta["source"] == "data_gen.rope"
  assert ds.meta["n_segments"] == n_segments == gen.N_VERTICES
  assert ds.meta["render_fps"] > 0 and ds.meta["physics_steps_per_s"] > 0


def test_generator_pokes_move_the_rope_a_little(generated):
  gen, ds = generated
  same = ds.traj_id[1:] == ds.traj_id[:-1]
  changed = (ds.obs[1:] != ds.obs[:-1]).reshape(15, -1).sum(axis=1)[same]
  assert np.all(changed > 0)
  assert np.all(changed < 0.1 * 64 * 64)  # related, not a new scene
  moved = np.abs(np.diff(ds.segments, axis=0)).max(axis=(1, 2))[same]
  assert np.all(moved < 0.15)
  # The rope stays on the table and out of the pegs.
  assert np.abs(ds.segments).max() < gen.INTERIOR_HALF
  for center in gen.PEG_CENTERS:
    gap = np.hypot(*(ds.segments - np.asarray(center, np.float32)).T)
    assert gap.min() > gen.PEG_RADIUS
  # Each trajectory starts from its own rope.
  assert not np.array_equal(ds.obs[0], ds.obs[8])


def test_generator_is_deterministic(generated):
  gen, ds = generated
  again = gen.generate(n_trajectories=2, trajectory_len=8, seed=0)
  for key in ("obs", "segments", "pos", "traj_id", "t"):
    assert getattr(again, key).tobytes() == getattr(ds, key).tobytes()
  other = gen.generate(n_trajectories=1, trajectory_len=2, seed=1)
  assert not np.array_equal(other.segments[0], ds.segments[0])


def test_generator_frames_render_from_segments(generated):
  gen, ds = generated
  np.testing.assert_array_equal(gen.render_segments(ds.segments), ds.obs)


def test_generator_binary(tmp_path):
  out = tmp_path / "rope.npz"
  done = subprocess.run(
      [sys.executable, "-m", "data_gen.rope", "--n_trajectories=1",
       "--trajectory_len=3", "--seed=2", f"--out={out}"],
      cwd=REPO_ROOT, capture_output=True, text=True, timeout=120, check=False)
  assert done.returncode == 0, done.stderr
  assert "frames/s" in done.stdout
  ds = TrajectoryDataset.load(out)
  assert ds.obs.shape == (3, 64, 64) and ds.meta["seed"] == 2
