r"""Scaling curves: each stage's time and peak memory against the number of
frames N, and against the device count (p2v_jax/paper/scaling.py).

  python -m experiments.scaling --out=DIR \
      [--sizes=1000,3000,10000,30000,100000,300000,1000000 \
       --search_max=30000 --knn_max=100000 --device_counts=1,2,4 \
       --device_n=10000]

Every point runs in a fresh process (so its peak memory is its own):
c_maze state rollouts of N frames (data_gen.navigation), then the stages
of measure_point. The device points force D CPU devices
(--xla_force_host_platform_device_count) and time the search and the
Plan2Vec step on a D-device mesh at --device_n frames. Each point is
kept in DIR/points/ as it finishes (a sweep started again reuses them).
Writes
DIR/scaling.json (every point, the fitted exponents, estimates for a
10 M-frame run on 8 and 64 devices) and DIR/scaling.png; prints a table.
"""

import json
import os
import subprocess
import sys
import tempfile

from absl import app
from absl import flags

_OUT = flags.DEFINE_string("out", None, "Output folder.")
_SIZES = flags.DEFINE_list(
    "sizes", ["1000", "3000", "10000", "30000", "100000", "300000",
              "1000000"], "Frame counts N.")
_SEARCH_MAX = flags.DEFINE_integer("search_max", 30_000,
                                   "Largest N of the all-pairs search.")
_KNN_MAX = flags.DEFINE_integer("knn_max", 100_000,
                                "Largest N of the embedding kNN.")
_DEVICE_COUNTS = flags.DEFINE_list("device_counts", ["1", "2", "4"],
                                   "Mesh sizes of the device points.")
_DEVICE_N = flags.DEFINE_integer("device_n", 10_000,
                                 "N of the device points.")
_POINT = flags.DEFINE_integer("point", 0, "Internal: measure one N.")
_DEVICES = flags.DEFINE_integer("devices", 1, "Internal: mesh size.")
_STAGES = flags.DEFINE_list("stages", [], "Internal: stages to run.")
_JSON = flags.DEFINE_string("json", "", "Internal: where a point goes.")
flags.DEFINE_alias("workdir", "out")

TARGET_N = 10_000_000


def _measure(n: int, devices: int, stages: list[str], path: str) -> None:
  """One point, in this process."""
  # pylint: disable=import-outside-toplevel
  import time
  from data_gen import layouts, navigation
  from p2v_jax import files
  from p2v_jax import mesh as mesh_lib
  from p2v_jax.paper import scaling
  start = time.perf_counter()
  ds = navigation.generate(layouts.load_layout("c_maze"),
                           n_rollouts=n // 10, rollout_len=10, seed=0)
  data_s = time.perf_counter() - start
  mesh = mesh_lib.data_mesh(devices) if devices > 1 else None
  out = scaling.measure_point(
      ds.obs, ds.prev_index(), ds.next_index(),
      stages=tuple(stages) or scaling.STAGES, mesh=mesh,
      search_max=_SEARCH_MAX.value, knn_max=_KNN_MAX.value,
      log=lambda line: print(line, file=sys.stderr, flush=True))
  files.write_json(path, {"n": n, "devices": devices, "data_seconds": data_s,
                          "loadavg": os.getloadavg(), "stages": out})


def _run_point(n: int, devices: int, stages: list[str]) -> dict:
  """One point in a fresh process; kept in DIR/points/ so that a sweep
  started again with the same --out reuses the points it has."""
  done = os.path.join(_OUT.value, "points", f"n{n}_devices{devices}.json")
  if os.path.exists(done):
    with open(done) as f:
      return json.load(f)
  point = _run_fresh(n, devices, stages)
  # pylint: disable-next=import-outside-toplevel
  from p2v_jax import files
  files.write_json(done, point)
  return point


def _run_fresh(n: int, devices: int, stages: list[str]) -> dict:
  env = dict(os.environ)
  if devices > 1:
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") +
                        f" --xla_force_host_platform_device_count={devices}")
  with tempfile.TemporaryDirectory() as tmp:
    path = os.path.join(tmp, "point.json")
    cmd = [sys.executable, "-m", "experiments.scaling", f"--point={n}",
           f"--devices={devices}", f"--json={path}",
           f"--search_max={_SEARCH_MAX.value}", f"--knn_max={_KNN_MAX.value}"]
    if stages:
      cmd.append("--stages=" + ",".join(stages))
    proc = subprocess.run(cmd, env=env, check=False)
    if proc.returncode:
      raise RuntimeError(f"point N={n} devices={devices} failed")
    with open(path) as f:
      return json.load(f)


def main(argv):
  del argv
  if _POINT.value:
    _measure(_POINT.value, _DEVICES.value, _STAGES.value, _JSON.value)
    return 0
  if not _OUT.value:
    print("error: --out is required", file=sys.stderr)
    return 1
  # pylint: disable=import-outside-toplevel
  import platform
  from p2v_jax import files
  from p2v_jax.paper import scaling
  from p2v_jax.plots import scaling_figure
  by_n = [_run_point(int(n), 1, []) for n in _SIZES.value]
  by_devices = [_run_point(_DEVICE_N.value, int(d),
                           ["neighbor_search", "plan2vec_step"])
                for d in _DEVICE_COUNTS.value]
  fits = scaling.fit_exponents(by_n)
  estimate = {}
  for stage, fit in fits.items():
    estimate[stage] = {f"devices_{d}": scaling.extrapolate(fit, TARGET_N, d)
                       for d in (1, 8, 64)}
  report = {"by_n": by_n, "by_devices": by_devices,
            "device_n": _DEVICE_N.value, "fits": fits,
            "estimate_10m_frames_s": estimate,
            "estimate_note": (
                "a N^b fitted on N >= 10 000 (1 device), divided by the "
                "device count as perfect data parallelism would; seconds "
                "per call of each stage (per step for plan2vec_step, per "
                "query for the query stages)"),
            "machine": {"cpus": os.cpu_count(), "node": platform.node(),
                        "loadavg": os.getloadavg()},
            **files.git_commit()}
  os.makedirs(_OUT.value, exist_ok=True)
  files.write_json(os.path.join(_OUT.value, "scaling.json"), report)
  scaling_figure.plot_scaling(os.path.join(_OUT.value, "scaling.png"), report)
  print(f"{'stage':16s} {'exponent':>8s}  seconds at N = 1e3 .. (1 device)")
  for stage in scaling.STAGES:
    times = [p["stages"].get(stage, {}).get("seconds") for p in by_n]
    shown = " ".join("-" if t is None else f"{t:.3g}" for t in times)
    exp = fits.get(stage, {}).get("exponent")
    print(f"{stage:16s} {'-' if exp is None else f'{exp:8.2f}'}  {shown}")
  print(f"wrote {os.path.join(_OUT.value, 'scaling.json')}")
  return 0


if __name__ == "__main__":
  app.run(main)
