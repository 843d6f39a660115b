"""The seed-sweep library on a tiny config: runs, summary, read-back."""

import pytest

from experiments.configs import nav
from experiments.configs import sweep as sweep_configs
from p2v_jax.data.sources import make_dataset
from p2v_jax.paper import seed_sweeps


def tiny_sweep():
  sweep = sweep_configs.get_config("nav,smoke")
  sweep.seeds = (0, 1)
  sweep.overrides = ("data.n_rollouts=30", "local_metric.steps=200",
                     "plan2vec.steps=200", "plan2vec.checkpoint_every=200",
                     "eval.episodes=50", 'eval.baselines=["random"]',
                     "figures=false")
  return sweep


@pytest.mark.slow
def test_sweep_runs_each_seed_once_and_reads_them_back(tmp_path,
                                                        monkeypatch):
  lines = []
  summary = seed_sweeps.run_sweep(tiny_sweep(), str(tmp_path),
                                  nav.get_config, make_dataset,
                                  log=lines.append)
  assert len(summary) == 1 and summary[0]["seeds"] == [0, 1]
  assert (tmp_path / "c_maze_state_smoke" / "seed1" / "results.json").exists()

  def no_pipeline(*args, **kwargs):
    raise AssertionError("a finished run was recomputed")

  monkeypatch.setattr(seed_sweeps.pipeline, "train_and_evaluate",
                      no_pipeline)
  again = seed_sweeps.run_sweep(tiny_sweep(), str(tmp_path), nav.get_config,
                                make_dataset, log=lines.append)
  assert again == summary
  assert len(lines) == 4
