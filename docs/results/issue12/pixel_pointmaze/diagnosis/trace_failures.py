"""Where the failed episodes of one task stand, step by step (ground truth
read for the report only): the pixel-trained agent of a workdir, observing
the affine stand-in for the renderer (`affine_observations.py`), in plan
mode with the workdir's own test-time settings.

  python trace_failures.py WORKDIR TASK [--prune_after=N]

For the first 4 failed episodes of TASK (20 episodes, the run's evaluation
seed), every 100th step: the agent's true xy, the true xy of the node it
localised on, and its waypoint mapped back through the affine fit.
"""
import dataclasses
import sys

import numpy as np

import affine_observations as ao
from data_gen import ogbench_maze
from p2v_jax import ogbench_pipeline as op
from p2v_jax.data import pixel_keypoints
from p2v_jax.eval import ogbench_eval


def main(workdir, task, prune_after):
  config, trained = ao.load(workdir)
  frames, data = pixel_keypoints.load_frames(op.dataset_path(config))
  fit = ao.fit_affine(data.qpos, trained.reader(frames))
  agent = op.with_agent_settings(trained, config).agent
  if prune_after is not None:
    agent = dataclasses.replace(agent, prune_after=prune_after)
  keep = np.load(workdir + "/graph_nodes.npy")
  node_xy = data.qpos[keep][:, :2]
  out = ogbench_eval.run_episodes(
      lambda: ao.Affine(ogbench_maze.make_env(config.dataset), fit), agent,
      [dict(task_id=task)] * 20, config.seed + config.eval.seed_offset,
      "plan", config.agent.patience, record=True)
  print(f"task {task}: success {out['success'].mean():.2f}, prune_after "
        f"{agent.prune_after}")
  for i in np.nonzero(~out["success"])[0][:4]:
    print(f"episode {i}, goal xy {np.round(out['goal_xy'][i], 2)}")
    for t in [*range(0, int(out["steps"][i]), 100), int(out["steps"][i]) - 1]:
      waypoint = np.linalg.lstsq(fit[:2].T, out["waypoint"][i, t] - fit[2],
                                 rcond=None)[0]
      print(f"  step {t:4d}: xy {np.round(out['xy'][i, t], 2)}, node xy "
            f"{np.round(node_xy[out['node'][i, t]], 2)}, waypoint xy "
            f"{np.round(waypoint, 2)}")


if __name__ == "__main__":
  flags = [a for a in sys.argv[3:] if a.startswith("--prune_after=")]
  main(sys.argv[1], int(sys.argv[2]),
       int(flags[0].split("=")[1]) if flags else None)
