r"""Times each stage of the pipeline and writes the entries as a JSON list.

  python -m experiments.benchmark --out=FILE.json [--n=10000 \
      --layout=c_maze --repeats=3 --smoke]

--smoke uses n=1000 and one repeat unless --n / --repeats are given.
"""

import json
import os
import sys
import tempfile

from absl import app
from absl import flags

from p2v_jax import benchmark

_OUT = flags.DEFINE_string("out", None, "Output .json path.")
_N = flags.DEFINE_integer("n", 10000, "State points (n // 10 rollouts).")
_LAYOUT = flags.DEFINE_string("layout", "c_maze", "Layout name or path.")
_REPEATS = flags.DEFINE_integer("repeats", 3, "Steady-state calls per piece.")
_SMOKE = flags.DEFINE_bool("smoke", False, "Small, fast settings.")
flags.mark_flag_as_required("out")


def main(argv):
  if len(argv) > 1:
    raise app.UsageError(f"unexpected arguments: {argv[1:]}")
  given = {name: flag.value for name, flag in
           (("n", _N), ("repeats", _REPEATS)) if flags.FLAGS[name].present}
  if _SMOKE.value:
    settings = benchmark.smoke_settings(layout=_LAYOUT.value, **given)
  else:
    settings = benchmark.Settings(n=_N.value, layout=_LAYOUT.value,
                                  repeats=_REPEATS.value)
  entries = benchmark.run_all(
      settings, log=lambda line: print(line, file=sys.stderr, flush=True))
  path = os.path.abspath(_OUT.value)
  folder = os.path.dirname(path)
  os.makedirs(folder, exist_ok=True)
  fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-",
                             suffix=os.path.basename(path))
  try:
    with os.fdopen(fd, "w") as f:
      json.dump(entries, f, indent=2, allow_nan=False)
      f.write("\n")
    os.replace(tmp, path)
  except BaseException:
    if os.path.exists(tmp):
      os.unlink(tmp)
    raise
  print(benchmark.format_table(entries))
  print(f"wrote {path}")


if __name__ == "__main__":
  app.run(main)
