"""Checks that a run killed with SIGKILL and restarted ends like an
uninterrupted one (same results.json metrics, byte-identical embedding.npy),
and that the same seed run twice gives the same bytes.

Runs start as `python -m experiments.run` subprocesses from the current
folder (the repository root); with `config.num_processes` > 1 as
`python -m experiments.launch --num_processes=N -- ...`, and a kill then
stops every process of the run at once (SIGKILL to its process group).
With `config.damage_latest` the newest checkpoint the killed run left is
truncated before the last restart, which must set it aside and resume
from the one before it.
"""

from __future__ import annotations

import contextlib
import filecmp
import os
import shutil
import signal
import subprocess
import sys
import time
from typing import Any

import ml_collections

from p2v_jax import checkpoint
from p2v_jax import files

# results.json keys that may differ between equal runs
IGNORED = ("timings_s", "compile", "commit", "dirty")


def start(config: ml_collections.ConfigDict, workdir: str,
          stderr: Any = subprocess.DEVNULL) -> subprocess.Popen:
  """Starts experiments.run on `config.run_config` into `workdir` (through
  experiments.launch when `config.num_processes` > 1), in a session of its
  own so that `kill` reaches every process."""
  args = [f"--config={config.run_config}", f"--workdir={workdir}",
          *config.run_flags]
  processes = config.get("num_processes", 1)
  cmd = ([sys.executable, "-m", "experiments.launch",
          f"--num_processes={processes}", "--", *args] if processes > 1
         else [sys.executable, "-m", "experiments.run", *args])
  return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=stderr,
                          start_new_session=True)


def kill(proc: subprocess.Popen) -> None:
  """SIGKILL to every process of the run `start` began."""
  with contextlib.suppress(ProcessLookupError):
    os.killpg(proc.pid, signal.SIGKILL)
  proc.wait()


def damage_newest_checkpoint(workdir: str) -> str | None:
  """Truncates the largest file of the newest checkpoint step under
  WORKDIR/checkpoints to half its size; returns that step's folder."""
  root = os.path.join(workdir, "checkpoints")
  newest = None
  for stage_dir, subdirs, _ in os.walk(root):
    for name in subdirs:
      if name.isdigit():
        step_dir = os.path.join(stage_dir, name)
        if newest is None or os.path.getmtime(step_dir) > os.path.getmtime(
            newest):
          newest = step_dir
  if newest is None:
    return None
  found = [os.path.join(r, n) for r, _, names in os.walk(newest)
           for n in names if n != checkpoint.MANIFEST]
  victim = max(found, key=os.path.getsize)
  with open(victim, "r+b") as f:
    f.truncate(os.path.getsize(victim) // 2)
  return os.path.abspath(newest)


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
  walls = []
  for folder in (ref, repeat):
    t0 = time.time()
    if start(config, folder).wait() != 0:
      raise RuntimeError(f"run into {folder} failed")
    walls.append(time.time() - t0)
  kill_after = list(map(float, config.kill_after))
  fractions = [f for f in config.get("kill_fractions", ()) if f > 0]
  if fractions:  # fractions of the reference's wall time
    kill_after = [f * walls[0] for f in fractions]
  kills = []
  for seconds in kill_after:
    proc = start(config, killed)
    t0 = time.time()
    try:
      proc.wait(timeout=seconds)
      kills.append({"after_s": round(seconds, 1), "killed": False})
    except subprocess.TimeoutExpired:
      kill(proc)
      kills.append({"after_s": round(time.time() - t0, 1), "killed": True})
  damaged = (damage_newest_checkpoint(killed)
             if config.get("damage_latest", False) else None)
  proc = start(config, killed, stderr=subprocess.PIPE)
  _, err = proc.communicate()
  if proc.returncode != 0:
    raise RuntimeError(f"resumed run into {killed} failed: "
                       f"{err.decode(errors='replace')[-500:]}")
  warnings = [line for line in err.decode(errors="replace").splitlines()
              if line.startswith("warning: checkpoint")]
  emb = lambda d: os.path.join(d, "embedding.npy")
  same = lambda a, b: filecmp.cmp(emb(a), emb(b), shallow=False)
  summary = {}
  if config.get("damage_latest", False):
    summary.update(damaged_checkpoint=damaged, warnings=warnings,
                   damage_detected=(
                       damaged is not None and len(warnings) == 1
                       and damaged in warnings[0]))
  return {"config": config.run_config, "kills": kills,
          "num_processes": config.get("num_processes", 1),
          "reference_wall_s": round(walls[0], 1), **summary,
          "resumed_metrics_equal": metrics(ref) == metrics(killed),
          "resumed_embedding_identical": same(ref, killed),
          "repeat_metrics_equal": metrics(ref) == metrics(repeat),
          "repeat_embedding_identical": same(ref, repeat),
          "success_rate": metrics(ref)["success_rate"]}


def passed(summary: dict[str, Any]) -> bool:
  return all(v for k, v in summary.items()
             if k.endswith(("_equal", "_identical", "_detected")))
