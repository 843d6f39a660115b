# Diagnosis (ground truth read for the report only): the pixel-trained agent of a
# workdir, observing the affine image of its true position in keypoint space
# (fitted on the frame file) instead of rendered frames.
#   python affine_observations.py WORKDIR            (a pixel workdir: its frames, its reader)
#   python affine_observations.py WORKDIR FRAMES.npz (a state workdir trained on
#       make_affine_states.py output: FRAMES' keypoints, background fitted with seed 0)
"""Diagnostic: the pixel-trained agent, observing the affine image of its
true position in keypoint space instead of rendered frames."""
import json, sys, numpy as np
from data_gen import ogbench_maze
from p2v_jax import ogbench_pipeline as op
from p2v_jax.eval import ogbench_eval
from p2v_jax.data import pixel_keypoints
import ml_collections


def load(wd):
  """(config, trained) of a finished workdir (its stages restored)."""
  with open(wd + "/config.json") as f:
    config = ml_collections.ConfigDict(json.load(f))
  return config, op.train(config, wd)


def fit_affine(qpos, kp):
  """Least-squares affine map [3, 2] from positions [N, 2] to keypoints."""
  design = np.concatenate([qpos, np.ones((len(kp), 1))], 1)
  fit, *_ = np.linalg.lstsq(design, kp, rcond=None)
  print("affine residual px median", np.median(np.linalg.norm(design @ fit - kp, axis=1)))
  return fit


class Affine:
  """An OGBench env whose observations and goal are the affine image of the
  true position."""
  def __init__(self, env, fit): self.env, self.fit = env, fit
  @property
  def unwrapped(self): return self.env.unwrapped
  def obs(self, xy): return (np.append(np.asarray(xy)[:2], 1.0) @ self.fit).astype(np.float32)
  def reset(self, **kw):
    _, info = self.env.reset(**kw); u = self.env.unwrapped
    return self.obs(u.get_xy()), dict(info, goal=self.obs(u.cur_goal_xy))
  def step(self, a):
    _, r, te, tr, info = self.env.step(a)
    return self.obs(self.env.unwrapped.get_xy()), r, te, tr, info


def evaluate(config, agent, fit):
  """OGBench's 5 tasks x 20 episodes in plan mode, observed through `fit`."""
  res = ogbench_eval.evaluate_tasks(
      lambda: Affine(ogbench_maze.make_env(config.dataset), fit), agent, 20,
      config.seed + config.eval.seed_offset, "plan", 50)
  return dict(success_rate=res["success_rate"], per_task=res["per_task"],
              mean_steps=res["mean_steps"])


if __name__ == "__main__":
  config, trained = load(sys.argv[1])
  if len(sys.argv) > 2:
    frames, data = pixel_keypoints.load_frames(sys.argv[2])
    kp = pixel_keypoints.ForegroundKeypoints.fit(frames, seed=0)(frames)
  else:
    frames, data = pixel_keypoints.load_frames(op.dataset_path(config))
    kp = trained.reader(frames)
  fit = fit_affine(data.qpos, kp)
  agent = op.with_agent_settings(trained, config).agent
  print(json.dumps(evaluate(config, agent, fit)))
