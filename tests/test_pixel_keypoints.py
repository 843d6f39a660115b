"""p2v_jax.data.pixel_keypoints (numpy) and the visual-pointmaze configs;
the rendered side is in test_ogbench_pixels.py."""

import numpy as np
import pytest

from experiments.configs import ogbench as ogbench_configs
from p2v_jax.data import pixel_keypoints
from p2v_jax.data.dataset import DataError


def _scene(rng, size=16):
  return rng.integers(0, 150, (size, size, 3), dtype=np.uint8)  # + blob < 256


def _with_blob(background, row, col, weight=(60, 20)):
  """A 2x2 blob at rows row..row+1, columns col..col+1: its top row
  brighter by weight[0], its bottom row by weight[1]."""
  frame = background.copy()
  frame[row, col:col + 2] += np.uint8(weight[0])
  frame[row + 1, col:col + 2] += np.uint8(weight[1])
  return frame


def test_keypoint_is_the_weighted_centroid_of_the_foreground():
  rng = np.random.default_rng(0)
  background = _scene(rng)
  reader = pixel_keypoints.ForegroundKeypoints(background, threshold=8)
  frames = np.stack([_with_blob(background, 3, 5), _with_blob(background,
                                                              10, 1)])
  # weights 52 on the top row, 12 on the bottom: row = r + 12 / 64
  np.testing.assert_allclose(reader(frames), [[3 + 12 / 64, 5.5],
                                              [10 + 12 / 64, 1.5]],
                             atol=1e-5)
  # differences at or under the threshold are background
  faint = _with_blob(background, 3, 5, weight=(8, 8))
  with pytest.raises(ValueError, match="nothing but the background"):
    reader(np.stack([frames[0], faint]))


def test_fit_recovers_the_background_from_moving_frames():
  rng = np.random.default_rng(1)
  background = _scene(rng)
  spots = rng.integers(0, 14, (40, 2))
  frames = np.stack([_with_blob(background, r, c) for r, c in spots])
  reader = pixel_keypoints.ForegroundKeypoints.fit(frames, max_frames=30)
  np.testing.assert_array_equal(reader.background, background)
  np.testing.assert_allclose(reader(frames)[:, 1], spots[:, 1] + 0.5,
                             atol=1e-5)


def test_bad_frames_and_round_trip(tmp_path):
  rng = np.random.default_rng(2)
  reader = pixel_keypoints.ForegroundKeypoints(_scene(rng), 5)
  with pytest.raises(ValueError, match="uint8"):
    reader(np.zeros((1, 16, 16, 3), np.float32))
  with pytest.raises(ValueError, match="background is"):
    reader(np.zeros((1, 8, 8, 3), np.uint8))
  path = str(tmp_path / "keypoints.npz")
  reader.save(path)
  again = pixel_keypoints.ForegroundKeypoints.load(path)
  np.testing.assert_array_equal(again.background, reader.background)
  assert again.threshold == 5
  with pytest.raises(DataError, match="keypoints.npz"):
    pixel_keypoints.ForegroundKeypoints.load(str(tmp_path / "keypoints.npz"
                                                 ".missing"))


def _frames_file(path, **overrides):
  arrays = dict(observations=np.zeros((6, 8, 8, 3), np.uint8),
                actions=np.zeros((6, 2), np.float32),
                terminals=np.array([0, 0, 1, 0, 0, 1], bool),
                qpos=np.zeros((6, 2), np.float32))
  arrays.update(overrides)
  np.savez(path, **{k: v for k, v in arrays.items() if v is not None})
  return path


def test_load_frames(tmp_path):
  frames, data = pixel_keypoints.load_frames(_frames_file(tmp_path / "a.npz"))
  assert frames.shape == (6, 8, 8, 3) and data.num_episodes == 2
  assert list(data.step) == [0, 1, 2, 0, 1, 2]
  with pytest.raises(ValueError, match=r"keypoints must be \[6, 2\]"):
    pixel_keypoints.with_keypoints(data, np.zeros((5, 2), np.float32))
  assert pixel_keypoints.with_keypoints(
      data, np.ones((6, 2), np.float32)).observations.shape == (6, 2)


@pytest.mark.parametrize("overrides, needle", [
    (dict(observations=np.zeros((6, 2), np.float32)), "uint8"),
    (dict(terminals=None), "missing"),
    (dict(terminals=np.zeros(6, bool)), "not marked terminal"),
    (dict(actions=np.zeros((5, 2), np.float32)), "has 5 rows"),
])
def test_bad_frame_files_are_one_line_data_errors(tmp_path, overrides,
                                                   needle):
  path = _frames_file(tmp_path / "bad.npz", **overrides)
  with pytest.raises(DataError, match=needle) as e:
    pixel_keypoints.load_frames(str(path))
  assert str(path) in str(e.value) and "\n" not in str(e.value)


def test_visual_configs():
  c = ogbench_configs.get_config("visual-pointmaze-large-navigate-v0")
  assert c.observation == "pixels" and c.dataset == (
      "pointmaze-large-navigate-v0")
  assert c.data.node_stride == 1 and c.pixels.stride == 10
  state = ogbench_configs.get_config("pointmaze-large-navigate-v0")
  assert "observation" not in state
  # every learned setting is the state config's; the agent's too, but
  # the stall rule (chosen on pixel validation goals, RESULTS.md)
  for group in ("local_metric", "plan2vec", "graph"):
    assert c[group].to_dict() == state[group].to_dict()
  agent, state_agent = c.agent.to_dict(), state.agent.to_dict()
  assert (agent.pop("prune_after"), state_agent.pop("prune_after")) == (20, 0)
  assert agent == state_agent
  assert ogbench_configs.get_config(
      "visual-pointmaze-medium-navigate-v0,smoke").pixels.max_episodes == 20
  with pytest.raises(ValueError, match="navigate"):
    ogbench_configs.get_config("visual-pointmaze-medium-stitch-v0")


def test_pixel_file_names_say_which_frames(tmp_path):
  from p2v_jax import ogbench_pipeline  # pylint: disable=import-outside-toplevel
  c = ogbench_configs.get_config("visual-pointmaze-medium-navigate-v0")
  c.data_dir = str(tmp_path)
  assert ogbench_pipeline.dataset_path(c) == str(
      tmp_path / "visual-pointmaze-medium-navigate-v0-first200-every10.npz")
  assert ogbench_pipeline.dense_path(c) == str(
      tmp_path / "visual-pointmaze-medium-navigate-v0-first20-every1.npz")
  smoke = ogbench_configs.get_config(
      "visual-pointmaze-medium-navigate-v0,smoke")
  smoke.data_dir = str(tmp_path)
  assert ogbench_pipeline.dataset_path(smoke) != ogbench_pipeline.dataset_path(c)
  # a given node-frame file without its dense file: an error, not a render
  c.data_path = str(_frames_file(tmp_path / "nodes.npz"))
  with pytest.raises(DataError, match="first20-every1.npz: no such file"):
    ogbench_pipeline.ensure_dataset(c)


def test_controller_data_reads_the_dense_frames(tmp_path):
  from p2v_jax import ogbench_pipeline  # pylint: disable=import-outside-toplevel
  c = ogbench_configs.get_config("visual-pointmaze-medium-navigate-v0")
  rng = np.random.default_rng(3)
  background = _scene(rng, 8)
  spots = rng.integers(0, 6, (6, 2))
  frames = np.stack([_with_blob(background, r, col) for r, col in spots])
  c.pixels.dense_path = str(_frames_file(tmp_path / "dense.npz",
                                         observations=frames))
  reader = pixel_keypoints.ForegroundKeypoints(background)
  nodes = pixel_keypoints.load_frames(c.pixels.dense_path)[1]
  dense = ogbench_pipeline.controller_data(c, nodes, reader)
  np.testing.assert_allclose(dense.observations[:, 1], spots[:, 1] + 0.5,
                             atol=1e-5)
  c.controller.max_episodes = 1  # the first episode's 3 frames only
  assert len(ogbench_pipeline.controller_data(c, nodes, reader).actions) == 3
  # states: the run's own data, first episodes
  assert ogbench_pipeline.controller_data(c, nodes, None).num_episodes == 1
