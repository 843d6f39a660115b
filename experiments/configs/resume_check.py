"""Kill-and-resume check configs: `get_config("<nav arg>")` or "smoke".

  --config=experiments/configs/resume_check.py:c_maze_state
  --config=experiments/configs/resume_check.py:smoke
  --config=experiments/configs/resume_check.py \
      --config.run_config=experiments/configs/rope.py:smoke

`run_config` is the --config of each experiments.run it starts (the nav.py
config of the arg unless overridden), `run_flags` its other flags.

A 2-process run killed at half the reference's wall time, its newest
checkpoint then damaged before the restart:

  --config=experiments/configs/resume_check.py:c_maze_state \
      --config.num_processes=2 --config.kill_fractions="(0.5,)" \
      --config.damage_latest=True
"""

import ml_collections


def get_config(arg: str = "c_maze_state") -> ml_collections.ConfigDict:
  smoke = arg == "smoke"
  c = ml_collections.ConfigDict()
  c.run_config = ("experiments/configs/nav.py:"
                  + ("c_maze_state,smoke" if smoke else arg))
  c.run_flags = ("--config.quiet=True", "--config.figures=False")
  # seconds into each attempt at which it is killed (SIGKILL)
  c.kill_after = (3.0, 12.0) if smoke else (3.0, 12.0, 30.0)
  # when set: kill at these fractions of the reference run's wall time
  # instead of kill_after
  c.kill_fractions = (0.0,)
  c.num_processes = 1  # > 1: every run through experiments.launch
  c.damage_latest = False  # truncate the newest checkpoint before the end
  return c
