"""DQN against the amount of data (paper Fig. 6 centre): one `dqn_run` per
(n_rollouts, seed) of a config (experiments/configs/dqn.py), rows kept in
WORKDIR/dqn.json and not recomputed when found there."""

from __future__ import annotations

from collections.abc import Callable
import os
import time
from typing import Any

import ml_collections
import numpy as np

from p2v_jax import files
from p2v_jax.baselines import dqn_run


def layout_name(layout: str) -> str:
  """A layout's name: itself, or a layout file's name without extension."""
  return os.path.splitext(os.path.basename(layout))[0]


def env_steps(config: ml_collections.ConfigDict, n_rollouts: int) -> int:
  """The DQN budget: as many env steps as the dataset has frames (10 a
  rollout), capped at `max_env_steps` when that is > 0."""
  steps = n_rollouts * 10
  return min(steps, config.max_env_steps) if config.max_env_steps > 0 \
      else steps


def _key(row: dict[str, Any]) -> tuple:
  return (row["layout"], row["n_rollouts"], row["env_steps"], row["seed"],
          row.get("obs", "state"))


def run_sweep(config: ml_collections.ConfigDict, workdir: str,
              log: Callable[[str], None] = print) -> list[dict[str, Any]]:
  """Runs the missing (n_rollouts, seed) rows of `config` into
  WORKDIR/dqn.json (rewritten atomically after each); returns every row."""
  os.makedirs(workdir, exist_ok=True)
  path = os.path.join(workdir, "dqn.json")
  rows = files.read_json(path)["rows"] if os.path.exists(path) else []
  layout = layout_name(config.layout)
  for n in config.n_rollouts:
    for seed in config.seeds:
      steps = env_steps(config, n)
      if (layout, n, steps, seed, config.obs) in {_key(r) for r in rows}:
        log(f"n_rollouts={n} seed={seed}: done before")
        continue
      began = time.perf_counter()
      suffix = "" if config.obs == "state" else f"_{config.obs}"
      out = dqn_run.dqn_run(
          config.layout, n, seed,
          os.path.join(workdir, "runs",
                       f"{layout}_n{n}_steps{steps}_s{seed}{suffix}"),
          obs=config.obs, env_steps=steps,
          reach_threshold=config.reach_threshold, num_envs=config.num_envs,
          updates_per_step=config.updates_per_step, smoke=config.smoke)
      rows.append(dict(layout=layout, n_rollouts=n, seed=seed,
                       seconds=round(time.perf_counter() - began, 2), **out))
      files.write_json(path, {"rows": rows}, indent=1)
      log(f"n_rollouts={n} env_steps={steps} seed={seed}: success "
          f"{out['success_rate']:.3f} (local metric acc "
          f"{out['local_metric_accuracy']:.3f}) in "
          f"{rows[-1]['seconds']:.1f}s")
  return rows


def summary_lines(config: ml_collections.ConfigDict,
                  rows: list[dict[str, Any]]) -> list[str]:
  """Mean ± std of success over the config's seeds, per n_rollouts."""
  layout, out = layout_name(config.layout), []
  for n in config.n_rollouts:
    vals = [r["success_rate"] for r in rows
            if _key(r)[:3] == (layout, n, env_steps(config, n))
            and r["seed"] in config.seeds
            and r.get("obs", "state") == config.obs]
    if vals:
      out.append(f"{layout} {config.obs} n_rollouts={n}: success "
                 f"{np.mean(vals):.3f} ± {np.std(vals):.3f} over "
                 f"{len(vals)} seeds")
  return out
