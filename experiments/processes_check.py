r"""One run in several processes against the same run in one process.

  python -m experiments.processes_check --out=DIR [--num_processes=2] \
      [-- <extra experiments.run flags>]

Runs the same experiments.run config three times: one process on one
device, one process on N forced CPU devices (the same N-device mesh as
below), and N processes of one device each through experiments.launch.
Prints (and writes to DIR/processes_check.json) each run's results.json
metrics that matter (success, path ratio, local-metric accuracy, graph
edges, baselines, devices, processes), whether the N-process metrics equal
the one-process N-device ones (every results.json key but timings,
compile and provenance) and whether embedding.npy is byte-identical;
exits 1 if not. With `-- --config.mesh_groups=G` (G divisible by N) the
N-process run must also equal the one-device run, bit for bit. The
default config is a tiny c_maze state run (about a minute each on 2
cores).
"""

import filecmp
import json
import os
import subprocess
import sys

from absl import app
from absl import flags

_OUT = flags.DEFINE_string("out", None, "Folder for the three runs.")
_NUM_PROCESSES = flags.DEFINE_integer("num_processes", 2, "Processes N.")
flags.mark_flag_as_required("out")

TINY = ["--config=experiments/configs/nav.py:c_maze_state,smoke",
        "--config.data.n_rollouts=40", "--config.local_metric.steps=400",
        "--config.local_metric.checkpoint_every=200",
        "--config.plan2vec.steps=400", "--config.plan2vec.checkpoint_every=200",
        "--config.eval.episodes=50", "--config.eval.baselines=('random',)",
        "--config.eval.closed_loop_episodes=10",
        "--config.controller.steps=250",
        "--config.figures=False", "--config.quiet=True"]
SHOWN = ("success_rate", "path_ratio", "baselines", "devices", "processes",
         "closed_loop")


def _run(args, workdir, devices=1, processes=1):
  env = dict(os.environ)
  if devices > 1:
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") +
                        f" --xla_force_host_platform_device_count={devices}")
  cmd = [sys.executable, "-m", "experiments.run", *args,
         f"--workdir={workdir}"]
  if processes > 1:
    cmd = [sys.executable, "-m", "experiments.launch",
           f"--num_processes={processes}", "--", *args,
           f"--workdir={workdir}"]
  if subprocess.run(cmd, env=env, check=False).returncode:
    raise RuntimeError(f"run into {workdir} failed")


def main(argv):
  # pylint: disable=import-outside-toplevel
  from p2v_jax import files
  from p2v_jax.paper import kill_resume
  args = TINY + list(argv[1:])
  n = _NUM_PROCESSES.value
  runs = {"1_process_1_device": (1, 1), f"1_process_{n}_devices": (n, 1),
          f"{n}_processes": (1, n)}
  rows = {}
  for name, (devices, processes) in runs.items():
    workdir = os.path.join(_OUT.value, name)
    if not os.path.exists(os.path.join(workdir, "results.json")):
      _run(args, workdir, devices, processes)
    results = files.read_json(os.path.join(workdir, "results.json"))
    rows[name] = {k: results.get(k) for k in SHOWN}
    rows[name]["local_metric_accuracy"] = results["local_metric"]["accuracy"]
    rows[name]["graph_edges"] = results["graph"]["edges"]
  single, one, many = (os.path.join(_OUT.value, k) for k in runs)
  drop = lambda m: {k: v for k, v in m.items()
                    if k not in ("devices", "processes")}
  same_bytes = lambda a, b: filecmp.cmp(os.path.join(a, "embedding.npy"),
                                        os.path.join(b, "embedding.npy"),
                                        shallow=False)
  grouped = any(a.startswith("--config.mesh_groups=") and
                a.split("=", 1)[1] not in ("0", "") for a in args)
  report = {
      "runs": rows, "args": args, "mesh_groups": grouped,
      f"{n}_processes_metrics_equal_1_process_{n}_devices": (
          drop(kill_resume.metrics(one)) == drop(kill_resume.metrics(many))),
      "embedding_identical": same_bytes(one, many),
      # equal to one device only with --config.mesh_groups (RESULTS.md)
      f"{n}_processes_metrics_equal_1_process_1_device": (
          drop(kill_resume.metrics(single)) == drop(
              kill_resume.metrics(many))),
      "embedding_identical_1_device": same_bytes(single, many),
      **files.git_commit()}
  text = json.dumps(report, indent=2)
  print(text)
  files.write_text(os.path.join(_OUT.value, "processes_check.json"),
                   text + "\n")
  ok = report["embedding_identical"] and report[
      f"{n}_processes_metrics_equal_1_process_{n}_devices"]
  if grouped:
    ok = ok and report["embedding_identical_1_device"] and report[
        f"{n}_processes_metrics_equal_1_process_1_device"]
  return 0 if ok else 1


if __name__ == "__main__":
  app.run(main)
