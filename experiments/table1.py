r"""Table 1 and Figures 4 / 6 from one command (paper §5.1).

  python -m experiments.table1 --workdir=workdirs/table1            # full
  python -m experiments.table1 --workdir=/tmp/t1 --smoke            # minutes

Runs every domain x observation x seed through the pipeline (Plan2Vec and
its baselines on the same graph and test pairs), DQN with the local metric
as reward on state input, the sample-efficiency sweep (Fig. 6 centre) and
the planning-cost sweep (Fig. 6 right); writes DIR/table1.md, table1.json,
table1_metrics.json, sample_efficiency.json, planning_cost.json and
DIR/figures/. Started again it resumes: finished pieces are read back.
"""

import sys

from absl import app
from absl import flags
from absl import logging

from p2v_jax.data import sources as common
from p2v_jax.baselines import dqn_run
from experiments.configs import nav
from p2v_jax.paper import table1_suite as suite_lib
from p2v_jax.data.dataset import DataError

_WORKDIR = flags.DEFINE_string("workdir", None, "Output folder.")
_SMOKE = flags.DEFINE_bool("smoke", False, "Smoke configs, one seed, small "
                           "sweeps: finishes in minutes.")
_DOMAINS = flags.DEFINE_list("domains", None, "Default: all three layouts.")
_OBS = flags.DEFINE_list("obs", None, "Default: state,image.")
_SEEDS = flags.DEFINE_list("seeds", None, "Default: 0,1,2 (smoke: 0).")
_DQN = flags.DEFINE_bool("dqn", True, "Run the DQN baseline (state and image input).")
_SAMPLE = flags.DEFINE_list(
    "sample_rollouts", None, "Fig. 6 centre: rollout counts (default "
    "10,30,100,300,1000; smoke 10,100); empty list to skip.")
_SAMPLE_SEEDS = flags.DEFINE_list("sample_seeds", None,
                                  "Seeds of the sample-efficiency sweep "
                                  "(default 0,1; smoke 0).")
_COST = flags.DEFINE_list(
    "cost_rollouts", None, "Fig. 6 right: rollouts of 10 frames per graph "
    "(default 100,1000,10000 = 1k-100k nodes; smoke 100,300); empty: skip.")
_COST_QUERIES = flags.DEFINE_integer("cost_queries", None,
                                     "Queries per graph (default 20; smoke 5).")
_COST_EDGES = flags.DEFINE_list(
    "cost_edges", ["unit", "score"], "Edge costs the planning-cost graphs "
    "are searched under (unit: hops; score: the config's floored metric "
    "scores); planning_cost.json holds the first.")
flags.mark_flags_as_required(["workdir"])


def _ints(values, default):
  values = default if values is None else values
  return tuple(int(v) for v in values if str(v).strip())


def main(argv):
  del argv
  logging.set_verbosity(logging.WARNING)
  smoke = _SMOKE.value
  spec = suite_lib.SuiteSpec(
      domains=tuple(_DOMAINS.value or suite_lib.table_lib.DOMAINS),
      obs=tuple(_OBS.value or ("state", "image")),
      seeds=_ints(_SEEDS.value, (0,) if smoke else (0, 1, 2)),
      smoke=smoke, dqn=_DQN.value,
      sample_rollouts=_ints(_SAMPLE.value, (10, 100) if smoke
                            else (10, 30, 100, 300, 1000)),
      sample_seeds=_ints(_SAMPLE_SEEDS.value, (0,) if smoke else (0, 1)),
      cost_rollouts=_ints(_COST.value, (100, 300) if smoke
                          else (100, 1000, 10000)),
      cost_queries=_COST_QUERIES.value or (5 if smoke else 20),
      cost_edges=tuple(_COST_EDGES.value))
  suite = suite_lib.Suite(spec, _WORKDIR.value, nav.get_config,
                          common.make_dataset, common.make_heldout,
                          dqn_run.dqn_run if spec.dqn else None)
  try:
    suite.run()
  except (DataError, ValueError, FloatingPointError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 1
  return 0


if __name__ == "__main__":
  app.run(main)
