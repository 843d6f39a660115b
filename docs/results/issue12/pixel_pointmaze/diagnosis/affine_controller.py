# Diagnosis: the pixel-trained metric/graph/Phi of WORKDIR with a controller
# trained on the noise-free affine image of the dense frames' positions
# (ground truth; for the diagnosis only), observed through the affine map.
import json, sys, tempfile, numpy as np
from data_gen import ogbench_maze
from p2v_jax import ogbench_pipeline as op
from p2v_jax import controller as controller_lib
from p2v_jax.eval import ogbench_eval
from p2v_jax.data import pixel_keypoints
import ml_collections
wd = sys.argv[1]; which = sys.argv[2]  # "affine" or "keypoints"
with open(wd + "/config.json") as f:
  config = ml_collections.ConfigDict(json.load(f))
trained = op.train(config, wd)
frames, data = pixel_keypoints.load_frames(op.dataset_path(config))
kp = trained.reader(frames)
design = np.concatenate([data.qpos, np.ones((len(kp), 1))], 1)
fit, *_ = np.linalg.lstsq(design, kp, rcond=None)
dframes, dense = pixel_keypoints.load_frames(op.dense_path(config))
dkp = trained.reader(dframes)
daff = (np.concatenate([dense.qpos, np.ones((len(dkp), 1))], 1) @ fit).astype(np.float32)
print("dense keypoint vs affine median", float(np.median(np.linalg.norm(dkp - daff, axis=1))))
obs = daff if which == "affine" else dkp
c = config.controller
control = controller_lib.train(obs, dense.actions, dense.episode, hidden=tuple(c.hidden),
    max_offset=c.max_offset, steps=c.steps, batch_size=c.batch_size,
    learning_rate=c.learning_rate, seed=config.seed + 11, workdir=tempfile.mkdtemp(),
    writer=None, quiet=True)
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
import dataclasses; agent = dataclasses.replace(agent, controller_net=control.net, controller_params=control.params)
res = ogbench_eval.evaluate_tasks(lambda: Affine(ogbench_maze.make_env(config.dataset)), agent, 20, config.seed + config.eval.seed_offset, "plan", 50)
print(json.dumps(dict(which=which, success_rate=res["success_rate"], per_task=res["per_task"], mean_steps=res["mean_steps"])))
