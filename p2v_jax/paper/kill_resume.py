"""Checks that a run killed with SIGKILL and restarted ends like an
uninterrupted one (same results.json metrics, byte-identical embedding.npy),
and that the same seed run twice gives the same bytes.

Runs start as `python -m experiments.run` subprocesses from the current
folder (the repository root).
"""

from __future__ import annotations

import filecmp
import os
import shutil
import signal
import subprocess
import sys
import time
from typing import Any

import ml_collections

from p2v_jax import files

# results.json keys that may differ between equal runs
IGNORED = ("timings_s", "compile", "commit", "dirty")


def start(config: ml_collections.ConfigDict, workdir: str) -> subprocess.Popen:
  """Starts experiments.run on `config.run_config` into `workdir`."""
  cmd = [sys.executable, "-m", "experiments.run",
         f"--config={config.run_config}", f"--workdir={workdir}",
         *config.run_flags]
  return subprocess.Popen(cmd, stdout=subprocess.DEVNULL,
                          stderr=subprocess.DEVNULL)


def _untimed(value: Any) -> Any:
  if not isinstance(value, dict):
    return value
  return {k: _untimed(v) for k, v in value.items()
          if not k.endswith("seconds")}


def metrics(workdir: str) -> dict[str, Any]:
  """results.json less what may differ between equal runs: IGNORED keys
  and wall-clock timings (keys ending in "seconds", at any depth)."""
  results = files.read_json(os.path.join(workdir, "results.json"))
  return _untimed({k: v for k, v in results.items() if k not in IGNORED})


def check(config: ml_collections.ConfigDict, workdir: str) -> dict[str, Any]:
  """Runs WORKDIR/reference and WORKDIR/repeat uninterrupted, then
  WORKDIR/killed killed after each of `config.kill_after` seconds of an
  attempt and finished by a last one; returns the comparison summary (its
  *_equal / *_identical entries all True when the check passes).

  Raises:
    RuntimeError: a run exited with an error.
  """
  shutil.rmtree(workdir, ignore_errors=True)
  ref, repeat, killed = (os.path.join(workdir, n)
                         for n in ("reference", "repeat", "killed"))
  for folder in (ref, repeat):
    if start(config, folder).wait() != 0:
      raise RuntimeError(f"run into {folder} failed")
  kills = []
  for seconds in map(float, config.kill_after):
    proc = start(config, killed)
    t0 = time.time()
    try:
      proc.wait(timeout=seconds)
      kills.append({"after_s": seconds, "killed": False})
    except subprocess.TimeoutExpired:
      proc.send_signal(signal.SIGKILL)
      proc.wait()
      kills.append({"after_s": round(time.time() - t0, 1), "killed": True})
  if start(config, killed).wait() != 0:
    raise RuntimeError(f"resumed run into {killed} failed")
  emb = lambda d: os.path.join(d, "embedding.npy")
  same = lambda a, b: filecmp.cmp(emb(a), emb(b), shallow=False)
  return {"config": config.run_config, "kills": kills,
          "resumed_metrics_equal": metrics(ref) == metrics(killed),
          "resumed_embedding_identical": same(ref, killed),
          "repeat_metrics_equal": metrics(ref) == metrics(repeat),
          "repeat_embedding_identical": same(ref, repeat),
          "success_rate": metrics(ref)["success_rate"]}


def passed(summary: dict[str, Any]) -> bool:
  return all(v for k, v in summary.items()
             if k.endswith(("_equal", "_identical")))
