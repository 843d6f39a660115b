# A state file whose observations are the affine image (fitted keypoint <- qpos) of its positions.
#   python make_affine_states.py FRAMES.npz STATES.npz OUT.npz
import numpy as np, sys
from p2v_jax.data import pixel_keypoints
frames, data = pixel_keypoints.load_frames(sys.argv[1])
reader = pixel_keypoints.ForegroundKeypoints.fit(frames, seed=0)
kp = reader(frames)
design = np.concatenate([data.qpos, np.ones((len(kp), 1))], 1)
fit, *_ = np.linalg.lstsq(design, kp, rcond=None)
print(fit)
with np.load(sys.argv[2]) as f:
  q = f["qpos"]
  obs = (np.concatenate([q, np.ones((len(q), 1))], 1) @ fit).astype(np.float32)
  np.savez(sys.argv[3], observations=obs, actions=f["actions"], terminals=f["terminals"], qpos=q)
