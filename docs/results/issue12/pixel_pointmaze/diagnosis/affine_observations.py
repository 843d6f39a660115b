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
wd = sys.argv[1]
with open(wd + "/config.json") as f:
  config = ml_collections.ConfigDict(json.load(f))
trained = op.train(config, wd)
if len(sys.argv) > 2:
  frames, data = pixel_keypoints.load_frames(sys.argv[2])
  kp = pixel_keypoints.ForegroundKeypoints.fit(frames, seed=0)(frames)
else:
  frames, data = pixel_keypoints.load_frames(op.dataset_path(config))
  kp = trained.reader(frames)
design = np.concatenate([data.qpos, np.ones((len(kp), 1))], 1)
fit, *_ = np.linalg.lstsq(design, kp, rcond=None)
print("affine residual px median", np.median(np.linalg.norm(design @ fit - kp, axis=1)))
class Affine:
  def __init__(self, env): self.env = env
  @property
  def unwrapped(self): return self.env.unwrapped
  def obs(self, xy): return (np.append(np.asarray(xy)[:2], 1.0) @ fit).astype(np.float32)
  def reset(self, **kw):
    _, info = self.env.reset(**kw); u = self.env.unwrapped
    return self.obs(u.get_xy()), dict(info, goal=self.obs(u.cur_goal_xy))
  def step(self, a):
    _, r, te, tr, info = self.env.step(a)
    return self.obs(self.env.unwrapped.get_xy()), r, te, tr, info
agent = op.with_agent_settings(trained, config).agent
res = ogbench_eval.evaluate_tasks(lambda: Affine(ogbench_maze.make_env(config.dataset)), agent, 20, config.seed + config.eval.seed_offset, "plan", 50)
print(json.dumps(dict(success_rate=res["success_rate"], per_task=res["per_task"], mean_steps=res["mean_steps"])))
