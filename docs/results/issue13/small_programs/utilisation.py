"""Cores in use per stage of one pipeline run: starts `experiments.run`
with the given flags, stamps each of its "[stage] done in" lines, samples
the process's CPU time (/proc/PID/stat, all threads) every 0.25 s and
prints, per stage, its wall seconds, CPU seconds and their ratio (2.0 =
both cores busy).

  python docs/results/issue13/small_programs/utilisation.py -- \
      --config=experiments/configs/nav.py:c_maze_state --workdir=W ...
"""
import os
import itertools
import re
import subprocess
import sys
import threading
import time

TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid):
  with open(f"/proc/{pid}/stat") as f:
    fields = f.read().rsplit(")", 1)[1].split()
  return (int(fields[11]) + int(fields[12])) / TICK


def main(args):
  env = dict(os.environ, P2V_COMPILE_CACHE="off",
             MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
  start = time.perf_counter()
  proc = subprocess.Popen([sys.executable, "-u", "-m", "experiments.run",
                           *args], stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True, env=env)
  samples = []  # (wall, cpu)

  def sample():
    while proc.poll() is None:
      try:
        samples.append((time.perf_counter() - start, cpu_seconds(proc.pid)))
      except (FileNotFoundError, ProcessLookupError):
        break
      time.sleep(0.25)
  thread = threading.Thread(target=sample)
  thread.start()
  marks = [("start", 0.0)]
  for line in proc.stdout:
    m = re.match(r"\[(\w+)\] done in", line)
    if m:
      marks.append((m.group(1), time.perf_counter() - start))
  proc.wait()
  thread.join()
  marks.append(("(exit: figures, writes, shutdown)", samples[-1][0]))

  def cpu_at(t):  # the last sample at or before t
    before = [c for w, c in samples if w <= t]
    return before[-1] if before else 0.0
  print(f"rc {proc.returncode}; wall {samples[-1][0]:.1f} s, CPU "
        f"{samples[-1][1]:.1f} s, {samples[-1][1] / samples[-1][0]:.2f} "
        f"cores on average")
  print("| stage (ends at the line) | wall s | CPU s | cores |")
  print("|---|---|---|---|")
  for (_, t0), (name, t1) in itertools.pairwise(marks):
    wall, cpu = t1 - t0, cpu_at(t1) - cpu_at(t0)
    print(f"| {name} | {wall:.1f} | {cpu:.1f} | {cpu / max(wall, 1e-9):.2f} |")


if __name__ == "__main__":
  argv = sys.argv[1:]
  main(argv[1:] if argv[:1] == ["--"] else argv)
