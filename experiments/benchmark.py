r"""Times each stage of the pipeline and writes the entries as a JSON list.

  python -m experiments.benchmark --out=FILE.json [--n=10000 \
      --layout=c_maze --repeats=3 --smoke --noimage --nopipeline]

--smoke uses n=1000 and one repeat unless --n / --repeats are given.
--only=graph_build[,matmul_f32] runs just those entries (no dataset, no
image, no pipeline); --graph_n sets graph_build's nodes (default: n).
--image (the default) also renders n 64x64 frames of the same rollouts
(timed: the `render_image` entry) and times the image networks of the
`<layout>_image` config on them.
"""

import dataclasses
import os
import sys
import tempfile
import time

from absl import app
from absl import flags
from absl import logging

from p2v_jax.data import sources as common
from experiments.configs import nav
from p2v_jax.paper import stage_timings as benchmark
from p2v_jax import files
from p2v_jax import pipeline

_OUT = flags.DEFINE_string("out", None, "Output .json path.")
_N = flags.DEFINE_integer("n", 10000, "State points (n // 10 rollouts).")
_LAYOUT = flags.DEFINE_string("layout", "c_maze", "Layout name or path.")
_REPEATS = flags.DEFINE_integer("repeats", 3, "Steady-state calls per piece.")
_SMOKE = flags.DEFINE_bool("smoke", False, "Small, fast settings.")
_IMAGE = flags.DEFINE_bool(
    "image", True, "Also time rendering and the image networks (siamese "
    "local metric, image neighbour search, Plan2Vec over its features) on "
    "n rendered frames.")
_PIPELINE = flags.DEFINE_bool(
    "pipeline", True, "Also time one whole c_maze_state pipeline run "
    "(~1 min; the smoke config with --smoke).")
_ONLY = flags.DEFINE_list(
    "only", None, "Run just these standalone entries (graph_build, "
    "matmul_f32), in order.")
_GRAPH_N = flags.DEFINE_integer("graph_n", 0, "Nodes of graph_build (0: n).")
flags.mark_flag_as_required("out")


def main(argv):
  if len(argv) > 1:
    raise app.UsageError(f"unexpected arguments: {argv[1:]}")
  logging.set_verbosity(logging.WARNING)  # orbax logs every save at INFO
  given = {name: flag.value for name, flag in
           (("n", _N), ("repeats", _REPEATS)) if flags.FLAGS[name].present}
  if _SMOKE.value:
    settings = benchmark.smoke_settings(layout=_LAYOUT.value, **given)
  else:
    settings = benchmark.Settings(n=_N.value, layout=_LAYOUT.value,
                                  repeats=_REPEATS.value)
  settings = dataclasses.replace(settings, graph_n=_GRAPH_N.value)
  if _ONLY.value:
    entries = benchmark.run_only(
        settings, _ONLY.value,
        log=lambda line: print(line, file=sys.stderr, flush=True))
    files.write_json(_OUT.value, entries, allow_nan=False)
    print(benchmark.format_table(entries))
    print(f"wrote {os.path.abspath(_OUT.value)}")
    return
  dataset = common.make_dataset(common.nav_data_config(
      settings.layout, max(settings.n // 10, 1), settings.seed))

  image_kw = {}
  if _IMAGE.value:
    data_config = common.nav_data_config(
        settings.layout, max(settings.n // 10, 1), settings.seed)
    data_config.obs = "image"
    start = time.perf_counter()
    image_dataset = common.make_dataset(data_config)
    render_timing = benchmark.render_timing_from_meta(
        image_dataset.meta, image_dataset.num_frames)
    render_timing["wall_s"] = time.perf_counter() - start
    image_config = nav.get_config("c_maze_image")  # its network sections
    image_config.layout = settings.layout
    image_kw = dict(image_dataset=image_dataset, image_config=image_config,
                    render_timing=render_timing)

  def run_pipeline():
    arg = "c_maze_state,smoke" if _SMOKE.value else "c_maze_state"
    config = nav.get_config(arg)
    config.quiet, config.figures = True, False
    with tempfile.TemporaryDirectory() as workdir:
      return pipeline.train_and_evaluate(config, workdir, common.make_dataset)

  entries = benchmark.run_all(
      settings, dataset,
      log=lambda line: print(line, file=sys.stderr, flush=True),
      run_pipeline=run_pipeline if _PIPELINE.value else None, **image_kw)
  files.write_json(_OUT.value, entries, allow_nan=False)
  print(benchmark.format_table(entries))
  print(f"wrote {os.path.abspath(_OUT.value)}")


if __name__ == "__main__":
  app.run(main)
