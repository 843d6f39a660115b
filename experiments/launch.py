r"""Starts N local processes of `experiments.run` as one multi-process run
(BUILD.md, the `experiments.launch` contract).

  python -m experiments.launch --num_processes=2 -- \
      --config=experiments/configs/nav.py:c_maze_state --workdir=workdirs/x

Each process gets JAX_COORDINATOR_ADDRESS (localhost, a free port),
JAX_NUM_PROCESSES and JAX_PROCESS_ID, joins the others through
jax.distributed (p2v_jax/distributed.py; gloo collectives on CPU) and runs
the same pipeline on the mesh of all their devices; only process 0 writes
the workdir. Process 0's output is shown; the others' go to
WORKDIR/logs/process_<i>.log. If one process fails the others are stopped
and its exit status is returned. On a cluster start `experiments.run`
once per host with the same three variables set (or let JAX detect them
under SLURM / Open MPI); README.md shows both.
"""

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time

from absl import app
from absl import flags

_NUM_PROCESSES = flags.DEFINE_integer("num_processes", 2,
                                      "Local processes to start.")
_PORT = flags.DEFINE_integer("port", 0,
                             "Coordinator port (0: a free one).")
_MODULE = flags.DEFINE_string("module", "experiments.run",
                              "The module each process runs.")


def _free_port() -> int:
  with socket.socket() as s:
    s.bind(("localhost", 0))
    return s.getsockname()[1]


def _workdir(args: list[str]) -> str | None:
  for i, arg in enumerate(args):
    if arg.startswith("--workdir="):
      return arg.split("=", 1)[1]
    if arg == "--workdir" and i + 1 < len(args):
      return args[i + 1]
  return None


def launch(num_processes: int, args: list[str], port: int = 0,
           module: str = "experiments.run") -> int:
  """Runs `python -m module *args` in `num_processes` processes; returns the
  first non-zero exit status (0 when all succeed)."""
  if num_processes < 1:
    raise ValueError(f"--num_processes must be >= 1, got {num_processes}")
  address = f"localhost:{port or _free_port()}"
  workdir = _workdir(args)
  log_dir = os.path.join(workdir or ".", "logs")
  procs = []
  with contextlib.ExitStack() as logs:
    for index in range(num_processes):
      _start(procs, logs, index, num_processes, address, module, args,
             log_dir)
    return _wait(procs, log_dir)


def _start(procs, logs, index, num_processes, address, module, args,
           log_dir):
  """Starts process `index`; all but process 0 write to their log file."""
  env = dict(os.environ, JAX_COORDINATOR_ADDRESS=address,
             JAX_NUM_PROCESSES=str(num_processes),
             JAX_PROCESS_ID=str(index))
  out = None
  if index:
    os.makedirs(log_dir, exist_ok=True)
    out = logs.enter_context(
        open(os.path.join(log_dir, f"process_{index}.log"), "w"))  # noqa: SIM115
  procs.append(subprocess.Popen(  # pylint: disable=consider-using-with
      [sys.executable, "-m", module, *args], env=env, stdout=out,
      stderr=subprocess.STDOUT if out else None))


def _wait(procs, log_dir) -> int:
  """Waits for every process; stops the rest when one fails."""

  def stop_all(signum=None, frame=None):
    del frame
    for p in procs:
      if p.poll() is None:
        p.send_signal(signum or signal.SIGTERM)
    deadline = time.monotonic() + 10  # then kill what still runs
    for p in procs:
      try:
        p.wait(max(0.0, deadline - time.monotonic()))
      except subprocess.TimeoutExpired:
        p.kill()

  signal.signal(signal.SIGTERM, stop_all)
  status = 0
  try:
    while any(p.poll() is None for p in procs):
      failed = [p.returncode for p in procs
                if p.returncode not in (None, 0)]
      if failed:
        status = failed[0]
        stop_all()
        break
      time.sleep(0.2)
    for p in procs:
      p.wait()
      if p.returncode and not status:
        status = p.returncode
  except KeyboardInterrupt:
    stop_all(signal.SIGINT)
    for p in procs:
      p.wait()
    status = 130
  if status:
    print(f"launch: a process exited with status {status}"
          + (f"; the others' logs are in {log_dir}" if len(procs) > 1
             else ""), file=sys.stderr)
  return status


def main(argv):
  return launch(_NUM_PROCESSES.value, argv[1:], _PORT.value, _MODULE.value)


if __name__ == "__main__":
  app.run(main)
