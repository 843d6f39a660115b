"""experiments.beyond on an executed (OGBench simulator) column."""

import dataclasses
import os

import pytest

from data_gen import ogbench_maze
from experiments import beyond as beyond_main
from experiments.configs import beyond as beyond_configs
from experiments.configs import ogbench as ogbench_configs
from p2v_jax import ogbench_pipeline
from p2v_jax.data.sources import make_dataset
from p2v_jax.paper import beyond
from p2v_jax.paper import beyond_executed

NAME = "pointmaze-medium-navigate-v0"


def test_planner_settings_drive_the_agent():
  config = ogbench_configs.get_config(NAME)
  plan = beyond_executed.planner_config(config, "astar")
  assert (plan.agent.mode, plan.agent.planner) == ("plan", "greedy")
  ahead = beyond_executed.planner_config(config, "lookahead")
  assert (ahead.agent.mode, ahead.agent.planner) == ("greedy", "lookahead")
  assert config.agent.mode == "plan"  # the input is left as it was
  with pytest.raises(ValueError, match="planner must be one of"):
    beyond_executed.planner_config(config, "teleport")

  # the test-time settings reach the agent, the hop planner included
  @dataclasses.dataclass(frozen=True)
  class Settings:
    prefilter: int = 0
    lookahead: int = 0
    full_speed: bool = False
    margin: float = 0.0
    commit_to_goal: bool = False
    hold_steps: int = 0
    prune_after: int = 0
    planner: str = "greedy"
    planner_depth: int = 0

  trained = ogbench_pipeline.Trained(agent=Settings(), data=None, nodes=0,
                                     graph_stats={}, local_metric={})
  agent = ogbench_pipeline.with_agent_settings(trained, ahead).agent
  assert (agent.planner, agent.planner_depth) == ("lookahead",
                                                   config.agent.planner_depth)
  assert agent.prefilter == config.agent.prefilter


@pytest.mark.slow
def test_executed_column_shares_its_base_and_resumes(tmp_path):
  data_dir = tmp_path / "data"
  train, val = ogbench_maze.generate(NAME, seed=0, episodes=4,
                                     progress=False)
  ogbench_maze.write(str(data_dir / f"{NAME}-val.npz"), val)
  ogbench_maze.write(str(data_dir / f"{NAME}.npz"), train)
  sweep = beyond_configs.get_config("smoke")
  sweep.columns = ("ogbench_medium_smoke",)
  sweep.combinations = (("mrn", "value_iteration"),)
  sweep.planners = ("greedy", "astar")
  sweep.latents = ()
  sweep.overrides = (f"data_dir={data_dir}", "local_metric.steps=200",
                     "plan2vec.steps=100", "controller.steps=250")
  work = tmp_path / "beyond"
  rows = beyond.run_beyond(sweep, str(work), beyond_main.get_config,
                           make_dataset, log=lambda _: None)
  assert len(rows) == 2
  for r in rows:
    # every executed step is a simulator step: feasible-only = success
    assert r["feasible_success"] == r["success"]
    assert 0.0 <= r["success"] <= 1.0
    assert r["feasible_hop_fraction"] == 1.0 and r["path_ratio"] is None
    assert r["seconds"] > 0
  assert all(r["asymmetry"] > 0 for r in rows)  # MRN's one-way part
  seed_dir = work / "ogbench_medium_smoke" / "seed0"
  base = seed_dir / "base"
  # the base stops before Phi; every run restores its graph and controller
  assert not (base / "embedding.npy").exists()
  timings = beyond.files.read_json(str(base / "timings.json"))
  assert set(timings) == set(beyond_executed.SHARED_STAGES)
  for combo in ("mrn-value_iteration",):
    run = seed_dir / combo
    assert (run / "graph.npz").stat().st_ino == (base / "graph.npz").stat(
    ).st_ino
    assert (run / "embedding.npy").exists()
    assert os.listdir(run / "checkpoints" / "controller") == os.listdir(
        base / "checkpoints" / "controller")
    results = beyond.files.read_json(str(run / "results.json"))
    assert set(results["planners"]) == {"greedy", "astar"}
    assert results["planners"]["greedy"]["planner_fraction"] == 0.0
    assert results["dataset"]["sha256"] == beyond.files.npz_content_sha256(
        data_dir / f"{NAME}.npz")
  results = seed_dir / "mrn-value_iteration" / "results.json"
  stamp = results.stat().st_mtime_ns
  again = beyond.run_beyond(sweep, str(work), beyond_main.get_config,
                            make_dataset, log=lambda _: None)
  assert again == rows
  assert results.stat().st_mtime_ns == stamp  # read back, not rerun
  merged = beyond.merge(str(tmp_path / "merged"), [str(work)])
  key = lambda r: (r["head"], r["planner"])
  assert sorted(merged, key=key) == sorted(rows, key=key)
  with pytest.raises(ValueError, match="executed columns know"):
    beyond_executed.run_combination(
        beyond.column_config(beyond_main.get_config, "ogbench_medium_smoke",
                             0, ()), str(base), str(tmp_path / "x"),
        ("lookahead", "dijkstra"))
