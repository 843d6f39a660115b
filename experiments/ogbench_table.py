r"""The OGBench table: our 3-seed mean +- std beside the peers' published
numbers, each with its source (BUILD.md, "OGBench results").

  python -m experiments.ogbench_table --out=docs/results/ogbench/table.md \
      workdirs/ogbench/*

Reads the results.json of every workdir given (OGBench runs of
experiments.run); writes the markdown table and, beside it, a .json with
each row's seeds, mean, std, per-task means and commits.
"""

import json
import sys

from absl import app
from absl import flags

from p2v_jax import files
from p2v_jax.paper import ogbench_table

_OUT = flags.DEFINE_string("out", None, "Markdown file to write.")
flags.mark_flags_as_required(["out"])


def main(argv):
  rows = ogbench_table.collect(argv[1:])
  if not rows:
    print("error: no finished OGBench workdir among the arguments",
          file=sys.stderr)
    return 1
  text = ogbench_table.markdown(rows)
  files.write_text(_OUT.value, text)
  summary = {key: ogbench_table.summarise(runs) for key, runs in rows.items()}
  json_path = _OUT.value.rsplit(".", 1)[0] + ".json"
  files.write_text(json_path, json.dumps(summary, indent=2, sort_keys=True))
  print(text)
  print(f"wrote {_OUT.value} and {json_path}")
  return 0


if __name__ == "__main__":
  app.run(main)
