r"""DQN vs data (paper Fig. 6 centre): success against environment steps.

  python -m experiments.dqn --layout=open_room --n_rollouts=10,30,100,300,1000 \
      --seeds=0,1,2 --workdir=DIR [--obs=image] [--smoke]

For each (n_rollouts, seed): generate n_rollouts x 10 passive frames, train
the state local metric on them as the pipeline does, then train a
goal-conditioned DQN with n_rollouts x 10 environment steps whose reward is
that learned metric (reached: f(s', g) <= --reach_threshold), and evaluate
it greedily with the environment's true-distance success (< 0.04, 50
steps) on Plan2Vec's 500 test pairs of the same dataset (success_rate) and
on 500 free-space starts and goals (success_rate_free_space). Rows go to DIR/dqn.json (written atomically; rows
already there are not recomputed). --smoke shrinks every stage (first seed,
first two n_rollouts, at most 200 env steps) to run in under a minute.
"""

import json
import os
import time

from absl import app
from absl import flags
from absl import logging
import numpy as np

from p2v_jax.baselines import dqn_run
from p2v_jax import files

_LAYOUT = flags.DEFINE_string("layout", "open_room", "Layout name or path.")
_N_ROLLOUTS = flags.DEFINE_list("n_rollouts", ["10", "100", "1000"],
                                "Passive rollouts of 10 frames; DQN gets "
                                "n_rollouts * 10 env steps.")
_SEEDS = flags.DEFINE_list("seeds", ["0"], "Seeds.")
_OBS = flags.DEFINE_enum("obs", "state", ["state", "image"],
                         "What the agent sees: its position, or the rendered "
                         "frame through the trained local metric's encoder.")
_WORKDIR = flags.DEFINE_string("workdir", None, "Output folder.")
_SMOKE = flags.DEFINE_bool("smoke", False, "Tiny run (< 1 min).")
_THRESHOLD = flags.DEFINE_float("reach_threshold", 1.0,
                                "Reached when f(s', g) <= this.")
_UPDATES = flags.DEFINE_float("updates_per_step", 1.0,
                              "Gradient steps per env step.")
_NUM_ENVS = flags.DEFINE_integer("num_envs", 8, "Parallel training envs.")
flags.mark_flags_as_required(["workdir"])


def main(argv):
  del argv
  logging.set_verbosity(logging.WARNING)
  workdir = _WORKDIR.value
  os.makedirs(workdir, exist_ok=True)
  path = os.path.join(workdir, "dqn.json")
  rows = []
  if os.path.exists(path):
    with open(path) as f:
      rows = json.load(f)["rows"]
  sizes, seeds = list(map(int, _N_ROLLOUTS.value)), list(map(int,
                                                             _SEEDS.value))
  if _SMOKE.value:
    sizes, seeds = sizes[:2], seeds[:1]
  layout = os.path.splitext(os.path.basename(_LAYOUT.value))[0]
  budget = lambda n: min(n * 10, 200) if _SMOKE.value else n * 10
  for n in sizes:
    for seed in seeds:
      env_steps = budget(n)
      key = (layout, n, env_steps, seed, _OBS.value)
      if any((r["layout"], r["n_rollouts"], r["env_steps"], r["seed"],
              r.get("obs", "state")) == key for r in rows):
        print(f"n_rollouts={n} seed={seed}: done before", flush=True)
        continue
      began = time.perf_counter()
      run_dir = os.path.join(workdir, "runs",
                             f"{layout}_n{n}_steps{env_steps}_s{seed}"
                             + ("" if _OBS.value == "state" else
                                f"_{_OBS.value}"))
      out = dqn_run.dqn_run(
          _LAYOUT.value, n, seed, run_dir, obs=_OBS.value,
          env_steps=env_steps,
          reach_threshold=_THRESHOLD.value, num_envs=_NUM_ENVS.value,
          updates_per_step=_UPDATES.value, smoke=_SMOKE.value)
      success, accuracy = out["success_rate"], out["local_metric_accuracy"]
      rows.append(dict(layout=layout, n_rollouts=n, seed=seed,
                       seconds=round(time.perf_counter() - began, 2), **out))
      files.write_json(path, {"rows": rows}, indent=1)
      print(f"n_rollouts={n} env_steps={env_steps} seed={seed}: success "
            f"{success:.3f} (local metric acc {accuracy:.3f}) in "
            f"{rows[-1]['seconds']:.1f}s", flush=True)
  for n in sizes:
    vals = [r["success_rate"] for r in rows if r["layout"] == layout
            and (r["n_rollouts"], r["env_steps"]) == (n, budget(n))
            and r["seed"] in seeds and r.get("obs", "state") == _OBS.value]
    if vals:
      print(f"{layout} {_OBS.value} n_rollouts={n}: success {np.mean(vals):.3f} ± "
            f"{np.std(vals):.3f} over {len(vals)} seeds")
  return 0


if __name__ == "__main__":
  app.run(main)
