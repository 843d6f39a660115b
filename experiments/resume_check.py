r"""Checks that a run killed with SIGKILL and restarted ends like an
uninterrupted one (same results.json metrics, byte-identical embedding.npy).

  python -m experiments.resume_check \
      --config=experiments/configs/nav.py:c_maze_state \
      --kill_after=3,12,30 --out=/tmp/resume_check

Runs the config once uninterrupted (OUT/reference), then into OUT/killed:
starts it, kills it after each --kill_after seconds of that attempt, starts
it again, and lets the last attempt finish. Also runs the reference config a
second time (OUT/repeat) to check that the same seed gives the same bytes.
Prints one JSON summary line; exits 1 if anything differs.
"""

import filecmp
import json
import os
import shutil
import signal
import subprocess
import sys
import time

from absl import app
from absl import flags

_CONFIG = flags.DEFINE_string("config", None, "Config spec, as for run.py.")
_KILL = flags.DEFINE_list("kill_after", ["3", "12", "30"],
                          "Seconds into each attempt at which to SIGKILL.")
_OUT = flags.DEFINE_string("out", None, "Folder for the three workdirs.")
flags.mark_flags_as_required(["config", "out"])
IGNORED = ("timings_s",)


def start(workdir):
  cmd = [sys.executable, "-m", "experiments.run", f"--config={_CONFIG.value}",
         f"--workdir={workdir}", "--config.quiet=True", "--config.figures=False"]
  return subprocess.Popen(cmd, stdout=subprocess.DEVNULL,
                          stderr=subprocess.DEVNULL)


def metrics(workdir):
  with open(os.path.join(workdir, "results.json")) as f:
    results = json.load(f)
  results = {k: v for k, v in results.items() if k not in IGNORED}
  results["graph"].pop("search_seconds", None)
  return results


def main(argv):
  del argv
  shutil.rmtree(_OUT.value, ignore_errors=True)
  ref, repeat, killed = (os.path.join(_OUT.value, n)
                         for n in ("reference", "repeat", "killed"))
  for workdir in (ref, repeat):
    if start(workdir).wait() != 0:
      raise SystemExit(f"error: run into {workdir} failed")
  kills = []
  for seconds in map(float, _KILL.value):
    proc = start(killed)
    t0 = time.time()
    try:
      proc.wait(timeout=seconds)
      kills.append({"after_s": seconds, "killed": False})
    except subprocess.TimeoutExpired:
      proc.send_signal(signal.SIGKILL)
      proc.wait()
      kills.append({"after_s": round(time.time() - t0, 1), "killed": True})
  if start(killed).wait() != 0:
    raise SystemExit(f"error: resumed run into {killed} failed")
  emb = lambda d: os.path.join(d, "embedding.npy")
  summary = {
      "config": _CONFIG.value, "kills": kills,
      "resumed_metrics_equal": metrics(ref) == metrics(killed),
      "resumed_embedding_identical": filecmp.cmp(emb(ref), emb(killed),
                                                 shallow=False),
      "repeat_metrics_equal": metrics(ref) == metrics(repeat),
      "repeat_embedding_identical": filecmp.cmp(emb(ref), emb(repeat),
                                                shallow=False),
      "success_rate": metrics(ref)["success_rate"]}
  print(json.dumps(summary))
  return 0 if all(v for k, v in summary.items() if k.endswith(
      ("_equal", "_identical"))) else 1


if __name__ == "__main__":
  app.run(main)
