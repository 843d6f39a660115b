# Diagnosis (ground truth read for the report only): the pixel-trained metric,
# graph and Phi of WORKDIR with a controller retrained on the noise-free affine
# image of the dense frames' true positions ("affine") or, for comparison, on
# their keypoints ("keypoints"), observed through the affine map.
#   python affine_controller.py WORKDIR affine|keypoints
import dataclasses, json, sys, tempfile, numpy as np
from p2v_jax import ogbench_pipeline as op
from p2v_jax import controller as controller_lib
from p2v_jax.data import pixel_keypoints
from affine_observations import evaluate, fit_affine, load

config, trained = load(sys.argv[1])
which = sys.argv[2]
frames, data = pixel_keypoints.load_frames(op.dataset_path(config))
fit = fit_affine(data.qpos, trained.reader(frames))
dframes, dense = pixel_keypoints.load_frames(op.dense_path(config))
dkp = trained.reader(dframes)
daff = (np.concatenate([dense.qpos, np.ones((len(dkp), 1))], 1) @ fit).astype(np.float32)
print("dense keypoint vs affine median", float(np.median(np.linalg.norm(dkp - daff, axis=1))))
c = config.controller
control = controller_lib.train(
    daff if which == "affine" else dkp, dense.actions, dense.episode,
    hidden=tuple(c.hidden), max_offset=c.max_offset, steps=c.steps,
    batch_size=c.batch_size, learning_rate=c.learning_rate,
    seed=config.seed + 11, workdir=tempfile.mkdtemp(), writer=None, quiet=True)
agent = dataclasses.replace(op.with_agent_settings(trained, config).agent,
                            controller_net=control.net,
                            controller_params=control.params)
print(json.dumps(dict(which=which, **evaluate(config, agent, fit))))
