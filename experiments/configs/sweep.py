"""Seed-sweep configs: `get_config("<family>[,smoke]")`, family one of
nav (default), rope, streetlearn.

  --config=experiments/configs/sweep.py \
      --config.configs="('open_room_state','table_state','c_maze_state')"
  --config=experiments/configs/sweep.py:streetlearn
  --config=experiments/configs/sweep.py:nav,smoke \
      --config.overrides=data.n_rollouts=100 --config.tag=_n100

Every `configs` entry is a get_config arg of experiments/configs/<module>.py,
run once per seed; `overrides` ("dotted.key=value", values read as JSON
when they parse) apply to every run, `tag` suffixes the per-config folders.
"""

import ml_collections

# module, its default get_config args, and those of the smoke variant
PRESETS = {
    "nav": ("nav", ("c_maze_state",), ("c_maze_state,smoke",)),
    "rope": ("rope", ("",), ("smoke",)),
    "streetlearn": ("streetlearn", ("small", "medium"), ("tiny,smoke",)),
}


def get_config(arg: str = "nav") -> ml_collections.ConfigDict:
  parts = arg.split(",")
  family, smoke = parts[0], "smoke" in parts[1:]
  if family not in PRESETS or [p for p in parts[1:] if p != "smoke"]:
    raise ValueError(f"config arg must be '<{'|'.join(PRESETS)}>[,smoke]', "
                     f"got {arg!r}")
  module, full, small = PRESETS[family]
  c = ml_collections.ConfigDict()
  c.module = module  # experiments/configs/<module>.py
  c.configs = small if smoke else full  # its get_config args
  c.seeds = (0,) if smoke else (0, 1, 2)
  c.overrides = ()  # "dotted.key=value" strings, applied to every run
  c.tag = ""  # suffix of the per-config folders and of summary<tag>.json
  return c
