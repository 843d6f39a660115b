"""Test-time settings of finished pixel workdirs, scored on validation goals
(never the 5 tasks), with the affine stand-in for the renderer of
`affine_observations.py` (the pixel agent observes the affine image of its
true position in keypoint space: ~1 s per 100 episodes where rendering
takes ~10 min).

  python validation_screen.py WORKDIR '{}' '{"prune_after": 20}' ...

Each JSON argument is a set of `Agent` fields replaced on the workdir's
configured agent; one line of JSON per setting: 100 goals of validation
seed 4242 drawn as the run's own validation would draw them (cells the
-val.npz visits, at least half the maze's diameter apart).
"""
import dataclasses
import json
import sys

import affine_observations as ao
from data_gen import ogbench_maze
from p2v_jax import ogbench_pipeline as op
from p2v_jax.data import pixel_keypoints
from p2v_jax.eval import ogbench_eval


def main(workdir, specs):
  config, trained = ao.load(workdir)
  frames, data = pixel_keypoints.load_frames(op.dataset_path(config))
  fit = ao.fit_affine(data.qpos, trained.reader(frames))
  base = op.with_agent_settings(trained, config).agent
  visited = op.validation_visits(config)

  def make_env():
    return ao.Affine(ogbench_maze.make_env(config.dataset), fit)

  for spec in specs:
    settings = json.loads(spec)
    agent = dataclasses.replace(base, **settings)
    v = ogbench_eval.evaluate_validation(make_env, agent, 100, 4242, "plan",
                                         50, visited, 0.5)
    print(json.dumps(dict(wd=workdir.rstrip("/").split("/")[-1],
                          settings=settings, validation=v["success_rate"],
                          pruned=v["pruned_fraction"])), flush=True)


if __name__ == "__main__":
  main(sys.argv[1], sys.argv[2:])
