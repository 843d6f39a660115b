"""Tests of TrajectoryDataset: file round trip, indexing, validation."""

import json
import os
import re

import numpy as np
import pytest

from p2v_jax import files
from p2v_jax.data import dataset as dataset_lib
from p2v_jax.data.dataset import DataError, TrajectoryDataset


def two_trajectories(with_pos=True):
  """Trajectory 7 has 3 frames, then trajectory 3 has 2 frames."""
  obs = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [5.0, 5.0],
                  [5.0, 5.1]], np.float32)
  return TrajectoryDataset(
      obs=obs, traj_id=np.array([7, 7, 7, 3, 3], np.int32),
      t=np.array([0, 1, 2, 0, 1], np.int32),
      pos=obs * 2 if with_pos else None,
      meta={"source": "hand", "seed": 3, "step": 0.1, "nested": {"a": [1]}})


def valid_arrays():
  ds = two_trajectories()
  return dict(obs=ds.obs, traj_id=ds.traj_id, t=ds.t, pos=ds.pos,
              meta=np.asarray(json.dumps(ds.meta)))


def write_npz(path, **arrays):
  with open(path, "wb") as f:
    np.savez(f, **arrays)
  return str(path)


def assert_refused(path, *words):
  with pytest.raises(DataError) as info:
    TrajectoryDataset.load(path)
  message = str(info.value)
  assert str(path) in message
  for word in words:
    assert word in message, message
  return message


# Round trip and indexing.


def test_save_load_round_trip(tmp_path):
  ds = two_trajectories()
  path = tmp_path / "ds.npz"
  ds.save(path)
  back = TrajectoryDataset.load(path)
  for name in ("obs", "traj_id", "t", "pos"):
    a, b = getattr(ds, name), getattr(back, name)
    assert a.dtype == b.dtype and a.shape == b.shape
    np.testing.assert_array_equal(a, b)
  assert back.meta == ds.meta
  assert back.num_frames == 5 and not back.is_image


def test_round_trip_images_without_pos(tmp_path):
  rng = np.random.default_rng(0)
  obs = rng.integers(0, 256, (4, 3, 5, 2), dtype=np.uint8)
  ds = TrajectoryDataset(obs=obs, traj_id=np.zeros(4, np.int32),
                         t=np.arange(4, dtype=np.int32))
  ds.save(tmp_path / "img.npz")
  back = TrajectoryDataset.load(tmp_path / "img.npz")
  assert back.is_image and back.pos is None and back.meta == {}
  assert back.obs.dtype == np.uint8
  np.testing.assert_array_equal(back.obs, obs)


def test_next_and_prev_index():
  ds = two_trajectories()
  np.testing.assert_array_equal(ds.next_index(), [1, 2, -1, 4, -1])
  np.testing.assert_array_equal(ds.prev_index(), [-1, 0, 1, -1, 3])
  assert ds.next_index().dtype == np.int32
  assert ds.prev_index().dtype == np.int32


def test_single_frame_trajectories_have_no_neighbours():
  ds = TrajectoryDataset(obs=np.zeros((3, 1), np.float32),
                         traj_id=np.array([0, 1, 2], np.int32),
                         t=np.zeros(3, np.int32))
  np.testing.assert_array_equal(ds.next_index(), [-1, -1, -1])
  np.testing.assert_array_equal(ds.prev_index(), [-1, -1, -1])


def test_select_trajectories():
  sub = two_trajectories().select_trajectories(np.array([3]))
  np.testing.assert_array_equal(sub.obs, two_trajectories().obs[3:])
  np.testing.assert_array_equal(sub.traj_id, [3, 3])
  np.testing.assert_array_equal(sub.next_index(), [1, -1])


# Validation: each bad file raises DataError naming it.


def test_missing_file(tmp_path):
  assert_refused(tmp_path / "nope.npz", "does not exist")


def test_truncated_file(tmp_path):
  path = tmp_path / "cut.npz"
  two_trajectories().save(path)
  data = path.read_bytes()
  path.write_bytes(data[:len(data) // 2])
  assert_refused(path)


def test_text_file_is_not_an_npz(tmp_path):
  path = tmp_path / "text.npz"
  path.write_text("this is not a numpy archive\n")
  assert_refused(path)


def test_empty_file_is_not_an_npz(tmp_path):
  path = tmp_path / "empty.npz"
  path.write_bytes(b"")
  assert_refused(path)


def test_npy_file_is_not_an_npz(tmp_path):
  path = tmp_path / "array.npz"
  with open(path, "wb") as f:
    np.save(f, np.zeros((5, 2), np.float32))
  assert_refused(path)


def test_missing_key(tmp_path):
  arrays = valid_arrays()
  del arrays["t"]
  assert_refused(write_npz(tmp_path / "no_t.npz", **arrays), "missing", "'t'")


@pytest.mark.parametrize("name,dtype", [("obs", np.float64),
                                        ("traj_id", np.int64),
                                        ("t", np.int64)])
def test_wrong_dtype(tmp_path, name, dtype):
  arrays = valid_arrays()
  arrays[name] = arrays[name].astype(dtype)
  path = write_npz(tmp_path / f"bad_{name}.npz", **arrays)
  assert_refused(path, name, np.dtype(dtype).name)


def test_traj_id_length_mismatch(tmp_path):
  arrays = valid_arrays()
  arrays["traj_id"] = arrays["traj_id"][:4]
  assert_refused(write_npz(tmp_path / "short.npz", **arrays), "traj_id")


def test_state_obs_must_be_2d(tmp_path):
  arrays = valid_arrays()
  arrays["obs"] = np.zeros((5, 2, 2), np.float32)
  assert_refused(write_npz(tmp_path / "obs3d.npz", **arrays), "obs")


def test_pos_wrong_shape(tmp_path):
  arrays = valid_arrays()
  arrays["pos"] = np.zeros((5, 3), np.float32)
  assert_refused(write_npz(tmp_path / "pos.npz", **arrays), "pos")


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_obs(tmp_path, bad):
  arrays = valid_arrays()
  arrays["obs"] = arrays["obs"].copy()
  arrays["obs"][2, 1] = bad
  assert_refused(write_npz(tmp_path / "nan.npz", **arrays), "NaN")


def test_empty_obs(tmp_path):
  path = write_npz(tmp_path / "empty_obs.npz",
                   obs=np.zeros((0, 2), np.float32),
                   traj_id=np.zeros(0, np.int32), t=np.zeros(0, np.int32))
  assert_refused(path, "empty")


def test_trajectory_split_in_two_runs(tmp_path):
  path = write_npz(tmp_path / "runs.npz", obs=np.zeros((4, 1), np.float32),
                   traj_id=np.array([0, 0, 1, 0], np.int32),
                   t=np.array([0, 1, 0, 2], np.int32))
  assert_refused(path, "two separate runs")


def test_trajectory_with_a_gap_in_t(tmp_path):
  path = write_npz(tmp_path / "gap.npz", obs=np.zeros((3, 1), np.float32),
                   traj_id=np.array([0, 0, 0], np.int32),
                   t=np.array([0, 1, 3], np.int32))
  assert_refused(path, "contiguous")


def test_meta_not_json(tmp_path):
  arrays = valid_arrays()
  arrays["meta"] = np.asarray("{not json")
  assert_refused(write_npz(tmp_path / "meta.npz", **arrays), "meta")


def test_pickled_object_array_is_refused_unopened(tmp_path):
  sentinel = tmp_path / "unpickled"

  class Trap:
    # Unpickling this object would create `sentinel`.
    def __reduce__(self):
      return (open, (str(sentinel), "w"))

  arrays = valid_arrays()
  arrays["obs"] = np.array([Trap()] * 5, dtype=object)
  path = write_npz(tmp_path / "pickle.npz", **arrays)
  assert not sentinel.exists()
  assert_refused(path, "pickle")
  assert not sentinel.exists()


def test_in_memory_dataset_is_validated():
  with pytest.raises(DataError, match="in-memory"):
    TrajectoryDataset(obs=np.zeros((3, 2), np.float64),
                      traj_id=np.zeros(3, np.int32),
                      t=np.arange(3, dtype=np.int32))


# Atomic save.


def test_save_leaves_no_temporary_files(tmp_path):
  two_trajectories().save(tmp_path / "ds.npz")
  assert sorted(os.listdir(tmp_path)) == ["ds.npz"]


def test_save_replaces_existing_file(tmp_path):
  path = tmp_path / "ds.npz"
  two_trajectories().save(path)
  other = TrajectoryDataset(obs=np.ones((2, 3), np.float32),
                            traj_id=np.zeros(2, np.int32),
                            t=np.arange(2, dtype=np.int32),
                            meta={"version": 2})
  other.save(path)
  back = TrajectoryDataset.load(path)
  np.testing.assert_array_equal(back.obs, other.obs)
  assert back.pos is None and back.meta == {"version": 2}
  assert sorted(os.listdir(tmp_path)) == ["ds.npz"]


def test_failed_save_keeps_previous_file(tmp_path, monkeypatch):
  path = tmp_path / "ds.npz"
  ds = two_trajectories()
  ds.save(path)
  before = path.read_bytes()

  def broken_savez(f, **arrays):
    f.write(b"PK half an archive")
    raise OSError("disk full")

  monkeypatch.setattr(dataset_lib.np, "savez", broken_savez)
  with pytest.raises(OSError, match="disk full"):
    ds.save(path)
  monkeypatch.undo()
  assert path.read_bytes() == before
  assert sorted(os.listdir(tmp_path)) == ["ds.npz"]


def test_save_creates_missing_folder(tmp_path):
  path = tmp_path / "a" / "b" / "ds.npz"
  two_trajectories().save(path)
  np.testing.assert_array_equal(TrajectoryDataset.load(path).t,
                                [0, 1, 2, 0, 1])


def image_dataset(n_traj=4, length=5, seed=0):
  rng = np.random.default_rng(seed)
  n = n_traj * length
  return TrajectoryDataset(
      obs=rng.integers(0, 256, (n, 16, 16), dtype=np.uint8),
      traj_id=np.repeat(np.arange(n_traj, dtype=np.int32), length),
      t=np.tile(np.arange(length, dtype=np.int32), n_traj), meta={})


def test_mapped_frames_equal_the_read_ones_and_are_read_only(tmp_path):
  ds = image_dataset()
  path = str(tmp_path / "d.npz")
  ds.save(path)
  mapped = TrajectoryDataset.load(path, map_frames=True)
  assert isinstance(mapped.obs, np.memmap)
  np.testing.assert_array_equal(mapped.obs, ds.obs)
  np.testing.assert_array_equal(mapped.traj_id, ds.traj_id)
  with pytest.raises(ValueError, match="read-only"):
    mapped.obs[0, 0, 0] = 1
  # the default reads the frames into memory
  assert not isinstance(TrajectoryDataset.load(path).obs, np.memmap)


def test_only_uncompressed_image_frames_are_mapped(tmp_path):
  states = two_trajectories()
  states.save(tmp_path / "s.npz")
  loaded = TrajectoryDataset.load(tmp_path / "s.npz", map_frames=True)
  assert not isinstance(loaded.obs, np.memmap)  # states are read whole
  ds = image_dataset()
  path = str(tmp_path / "c.npz")
  with open(path, "wb") as f:
    np.savez_compressed(f, obs=ds.obs, traj_id=ds.traj_id, t=ds.t)
  assert files.npz_memmap(path, "obs") is None  # compressed: cannot map
  assert files.npz_memmap(path, "absent") is None
  loaded = TrajectoryDataset.load(path, map_frames=True)
  assert not isinstance(loaded.obs, np.memmap)
  np.testing.assert_array_equal(loaded.obs, ds.obs)


def test_mapped_bytes_count_the_rows_touched(tmp_path):
  rng = np.random.default_rng(1)
  frames = rng.integers(0, 256, (64, 64, 64), dtype=np.uint8)  # 4 KiB rows
  path = str(tmp_path / "big.npz")
  files.savez(path, obs=frames)
  mapped = files.npz_memmap(path, "obs")
  assert files.mapped_bytes(path) == 0
  total = int(np.asarray(mapped[:8], np.int64).sum())  # reads 8 rows
  assert total == int(frames[:8].astype(np.int64).sum())
  touched = files.mapped_bytes(path)
  assert 8 * 4096 <= touched < frames.nbytes  # not the whole file
  del mapped


def test_content_hash_follows_the_arrays_not_the_zip(tmp_path):
  """A plain and a compressed save of the same arrays (other bytes) hash
  the same; one changed element does not."""
  arrays = dict(obs=np.arange(12, dtype=np.float32).reshape(4, 3),
                traj_id=np.zeros(4, np.int32))
  np.savez(tmp_path / "a.npz", **arrays)
  np.savez_compressed(tmp_path / "b.npz", **arrays)
  assert (tmp_path / "a.npz").read_bytes() != (tmp_path / "b.npz").read_bytes()
  digest = files.npz_content_sha256(tmp_path / "a.npz")
  assert files.npz_content_sha256(tmp_path / "b.npz") == digest
  assert re.fullmatch(r"[0-9a-f]{64}", digest)
  arrays["obs"][2, 1] += 1
  np.savez(tmp_path / "c.npz", **arrays)
  assert files.npz_content_sha256(tmp_path / "c.npz") != digest


def test_content_hash_leaves_out_the_generators_timings(tmp_path):
  """Two generations of the same arrays write different timings (and, from
  two checkouts, different layout paths) into `meta`: they hash the same; a changed content key of `meta` does not;
  a `meta` that is no JSON object is hashed as its bytes."""
  obs = np.arange(6, dtype=np.uint8).reshape(2, 3)

  def save(name, **meta):
    files.savez(tmp_path / name, obs=obs, meta=np.asarray(json.dumps(meta)))
    return files.npz_content_sha256(tmp_path / name)

  first = save("a.npz", seed=0, camera="top", render_s=79.5, render_fps=177.0,
               physics_s=172.2, physics_steps_per_s=2096.0,
               render_setup_s=0.98)
  again = save("b.npz", render_fps=1616.1, camera="top", seed=0,
               render_s=8.7, physics_s=32.2, physics_steps_per_s=11193.0,
               render_setup_s=0.17)
  assert again == first
  assert save("c.npz", seed=1, camera="top", render_s=79.5) != first
  assert save("d.npz", seed=0, camera="top") == first  # timings absent
  # the same layout read from another checkout's copy of its file
  placed = save("g.npz", seed=0, camera="top",
                layout_source="/work/a/data_gen/layouts/c_maze.json")
  assert placed == first
  assert save("h.npz", seed=0, camera="top",
              layout_source="/work/b/data_gen/layouts/c_maze.json") == placed
  files.savez(tmp_path / "e.npz", obs=obs, meta=np.asarray("not json"))
  files.savez(tmp_path / "f.npz", obs=obs, meta=np.asarray("not jsoN"))
  assert (files.npz_content_sha256(tmp_path / "e.npz")
          != files.npz_content_sha256(tmp_path / "f.npz"))


def test_content_hash_of_a_file_that_is_not_an_npz(tmp_path):
  path = tmp_path / "notes.npz"
  path.write_text("not a zip")
  with pytest.raises(DataError, match="notes.npz: cannot hash"):
    files.npz_content_sha256(path)
