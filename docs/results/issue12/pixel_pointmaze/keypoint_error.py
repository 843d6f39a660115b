"""How well a frame's foreground keypoint locates the ball (ground truth
read for this report only).

  python docs/results/issue12/pixel_pointmaze/keypoint_error.py FRAMES.npz ... > keypoint_error.json

For each frame file (data_gen.ogbench_pixels output): the background is
fitted as the pipeline fits it (ForegroundKeypoints.fit, seed 0); then 500
positions drawn uniformly (seed 0) among the file's own positions plus
N(0, 0.3) noise are rendered, and each keypoint is compared with the
renderer's projection of the ball's centre (PixelRenderer.ball_pixel), in
pixels and, through a least-squares affine map keypoint -> xy, in world
units. Also: foreground pixels per frame.
"""

import json
import os
import sys

import numpy as np

from data_gen import ogbench_pixels
from p2v_jax.data import pixel_keypoints


def report(path: str) -> dict:
  frames, data = pixel_keypoints.load_frames(path)
  reader = pixel_keypoints.ForegroundKeypoints.fit(frames, seed=0)
  name = os.path.basename(path).removeprefix("visual-").removesuffix(".npz")
  rng = np.random.default_rng(0)
  xy = data.qpos[rng.choice(len(data.qpos), 500)] + rng.normal(0, 0.3,
                                                              (500, 2))
  with ogbench_pixels.PixelRenderer(name) as renderer:
    test = renderer.render(xy)
    truth = renderer.ball_pixel(xy)
  keypoints = reader(test)
  error_px = np.linalg.norm(keypoints - truth, axis=1)
  design = np.concatenate([keypoints, np.ones((len(xy), 1))], axis=1)
  fit, *_ = np.linalg.lstsq(design, xy, rcond=None)
  error_units = np.linalg.norm(design @ fit - xy, axis=1)
  foreground = (reader.weights(test) > 0).sum(axis=(1, 2))
  return dict(file=os.path.basename(path), frames_in_file=len(frames),
              positions=len(xy),
              keypoint_error_px=dict(median=float(np.median(error_px)),
                                     p95=float(np.percentile(error_px, 95)),
                                     max=float(error_px.max())),
              affine_error_units=dict(
                  median=float(np.median(error_units)),
                  p95=float(np.percentile(error_units, 95)),
                  max=float(error_units.max())),
              foreground_pixels=dict(median=float(np.median(foreground)),
                                     min=int(foreground.min()),
                                     max=int(foreground.max())))


if __name__ == "__main__":
  print(json.dumps([report(p) for p in sys.argv[1:]], indent=2))
