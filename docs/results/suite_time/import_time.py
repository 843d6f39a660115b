"""Import time of ml_dtypes (every jax import pays it) by version.

Usage: python docs/results/suite_time/import_time.py DIR_A DIR_B ...
where each DIR holds one ml_dtypes version (`pip install --no-deps
--target DIR ml_dtypes==X`); '-' is the one installed in this interpreter.
Runs `import ml_dtypes` and `import jax` in fresh interpreters, the
versions interleaved, and prints the median wall time of each.
"""

import os
import statistics
import subprocess
import sys
import time


def wall(code: str, path: str) -> tuple[float, str]:
  env = dict(os.environ)
  if path != "-":
    env["PYTHONPATH"] = path
  start = time.perf_counter()
  out = subprocess.run([sys.executable, "-c", code], env=env, check=True,
                       capture_output=True, text=True).stdout.strip()
  return time.perf_counter() - start, out


def main(paths: list[str], repeats: int = 5) -> None:
  for code in ("import ml_dtypes; print(ml_dtypes.__version__)",
               "import jax, ml_dtypes; print(ml_dtypes.__version__)"):
    times = {p: [] for p in paths}
    names = {}
    for _ in range(repeats):
      for p in paths:
        seconds, names[p] = wall(code, p)
        times[p].append(seconds)
    for p in paths:
      print(f"{code.split(';')[0]:<24} ml_dtypes {names[p]:<6} median "
            f"{statistics.median(times[p]):.2f} s  (all: "
            f"{', '.join(f'{t:.2f}' for t in times[p])})")


if __name__ == "__main__":
  main(sys.argv[1:] or ["-"])
