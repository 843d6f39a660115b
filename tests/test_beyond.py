"""experiments.beyond: the table's rows, the shared base, resuming."""

import ml_collections
import pytest

from experiments import beyond as beyond_main
from experiments.configs import beyond as beyond_configs
from p2v_jax.data.sources import make_dataset
from p2v_jax.paper import beyond
from p2v_jax.plots import beyond_figure


def tiny_sweep():
  sweep = beyond_configs.get_config("smoke")
  sweep.combinations = (("l2", "value_iteration"), ("mrn", "expectile"))
  sweep.planners = ("greedy", "subgoal")
  sweep.latents = ()
  sweep.overrides = ("plan2vec.steps=100", "eval.episodes=30",
                     "data.n_rollouts=40")
  return sweep


@pytest.mark.slow
def test_beyond_writes_one_row_per_combination_and_resumes(tmp_path):
  sweep = tiny_sweep()
  log = []
  rows = beyond.run_beyond(sweep, str(tmp_path), beyond_main.get_config,
                           make_dataset, log=log.append)
  assert len(rows) == 2 * 2
  read = beyond.read_rows(str(tmp_path / "beyond.json"))
  assert read == rows
  today = [r for r in rows if r["today"]]
  assert len(today) == 1
  assert (today[0]["head"], today[0]["objective"],
          today[0]["planner"]) == ("l2", "value_iteration", "greedy")
  for r in rows:
    assert 0.0 <= r["feasible_success"] <= r["success"] <= 1.0
    assert r["seeds"] == [0] and r["seconds"] > 0
  mrn = [r for r in rows if r["head"] == "mrn"]
  assert all(r["asymmetry"] > 0 for r in mrn)
  # the local metric and graph trained once, shared by both runs
  seed_dir = tmp_path / "c_maze_state_smoke" / "seed0"
  base_graph = (seed_dir / "base" / "graph.npz").stat()
  for combo in ("l2-value_iteration", "mrn-expectile"):
    assert (seed_dir / combo / "graph.npz").stat().st_ino == base_graph.st_ino
  results = seed_dir / "mrn-expectile" / "results.json"
  stamp = results.stat().st_mtime_ns
  again = beyond.run_beyond(sweep, str(tmp_path), beyond_main.get_config,
                            make_dataset, log=log.append)
  assert again == rows
  assert results.stat().st_mtime_ns == stamp  # read back, not rerun
  assert "### c_maze_state_smoke" in (tmp_path / "beyond.md").read_text()
  assert (tmp_path / "beyond.png").stat().st_size > 0
  # one table from several folders; the verdict against today's row
  merged = beyond.merge(str(tmp_path / "merged"), [str(tmp_path)])
  key = lambda r: (r["head"], r["objective"], r["planner"])
  assert sorted(merged, key=key) == sorted(rows, key=key)
  (verdict,) = beyond.verdict(rows)
  best = max(r["feasible_success"] for r in rows)
  assert verdict["best_feasible_success"] == best
  assert verdict["gain_points"] == round(
      100 * (best - today[0]["feasible_success"]), 1)
  with pytest.raises(ValueError, match="missing"):
    beyond.merge(str(tmp_path / "m2"), [str(tmp_path / "nothing")])
  # a folder given twice would count each run twice in the means
  with pytest.raises(ValueError, match="the same run as"):
    beyond.merge(str(tmp_path / "m3"), [str(tmp_path), str(tmp_path)])


def test_bad_beyond_input_is_refused(tmp_path):
  with pytest.raises(ValueError, match="unknown column"):
    beyond.column_config(beyond_main.get_config, "mars", 0, ())
  path = tmp_path / "beyond.json"
  path.write_text('[{"column": "x"}]')
  with pytest.raises(ValueError, match="not a beyond.json"):
    beyond.read_rows(str(path))
  with pytest.raises(ValueError, match="smoke"):
    beyond_configs.get_config("big")
  assert isinstance(beyond_configs.get_config(), ml_collections.ConfigDict)


def _row(column, head, objective, planner, feasible, seconds, seeds=(0,)):
  return dict(column=column, head=head, objective=objective, planner=planner,
              latent=64, seeds=list(seeds), success=feasible,
              feasible_success=feasible, seconds=seconds,
              feasible_hop_fraction=1.0, path_ratio=1.0,
              triangle_violation_rate=0.0, asymmetry=0.0,
              today=(head, objective, planner) == beyond.TODAY)


def test_default_switch_needs_a_win_on_every_column():
  rows = [
      _row("a", "l2", "value_iteration", "greedy", 0.50, 100),
      _row("b", "l2", "value_iteration", "greedy", 0.20, 100),
      # +10 and +6 points, within 2x: qualifies
      _row("a", "l2", "expectile", "greedy", 0.60, 150),
      _row("b", "l2", "expectile", "greedy", 0.26, 190),
      # +30 on a, +4 on b: fails b's bar
      _row("a", "iqe", "value_iteration", "astar", 0.80, 110),
      _row("b", "iqe", "value_iteration", "astar", 0.24, 110),
      # +20 on both, 2.5x on a: too slow
      _row("a", "mrn", "value_iteration", "greedy", 0.70, 250),
      _row("b", "mrn", "value_iteration", "greedy", 0.40, 120),
      # only on one column: not a candidate
      _row("a", "l1", "value_iteration", "greedy", 0.99, 100),
      # another seed set than today's: not compared
      _row("b", "l1", "value_iteration", "greedy", 0.99, 100, seeds=(0, 1)),
  ]
  switch = beyond.default_switch(rows)
  assert switch["columns"] == ["a", "b"]
  assert switch["winner"] == ("l2", "expectile", "greedy")
  by = {tuple(c["combination"]): c for c in switch["candidates"]}
  assert set(by) == {("l2", "expectile", "greedy"),
                     ("iqe", "value_iteration", "astar"),
                     ("mrn", "value_iteration", "greedy")}
  assert by[("iqe", "value_iteration", "astar")]["gains"] == {"a": 30.0,
                                                              "b": 4.0}
  assert not by[("iqe", "value_iteration", "astar")]["qualifies"]
  assert by[("mrn", "value_iteration", "greedy")]["ratios"]["a"] == 2.5
  assert not by[("mrn", "value_iteration", "greedy")]["qualifies"]
  # the claim names the table's columns: a one-column merge says so
  assert ("Default switch: l2, expectile, greedy wins on every column of "
          "this table (2: a, b).") in beyond.markdown(rows)
  # without the qualifying rows nothing switches
  rest = [r for r in rows if r["objective"] != "expectile"]
  assert beyond.default_switch(rest)["winner"] is None
  assert "Default switch: none" in beyond.markdown(rest)


def test_gains_keep_partly_measured_combinations_for_the_figure(tmp_path):
  rows = [_row("a", "l2", "value_iteration", "greedy", 0.50, 100),
          _row("b", "l2", "value_iteration", "greedy", 0.20, 100),
          _row("a", "l2", "expectile", "greedy", 0.60, 150),
          _row("b", "l2", "expectile", "greedy", 0.16, 300),
          _row("a", "l1", "value_iteration", "greedy", 0.99, 100),
          _row("b", "l1", "value_iteration", "greedy", 0.99, 100,
               seeds=(0, 1))]
  columns, cells = beyond.gains(rows)
  assert columns == ["a", "b"]
  # +10 at 1.5x clears the bar; -4 at 3x does not
  assert cells[("l2", "expectile", "greedy")] == {
      "a": {"gain": 10.0, "ratio": 1.5, "qualifies": True},
      "b": {"gain": -4.0, "ratio": 3.0, "qualifies": False}}
  # measured on one column only (b's row has other seeds): kept, no b cell
  assert cells[("l1", "value_iteration", "greedy")] == {
      "a": {"gain": 49.0, "ratio": 1.0, "qualifies": True}}
  assert beyond.TODAY not in cells
  path = beyond_figure.plot_beyond(str(tmp_path / "b.png"), columns,
                                   {"a": 0.5, "b": 0.2}, cells, "the bar")
  with open(path, "rb") as f:
    assert f.read(8) == b"\x89PNG\r\n\x1a\n"


def test_a_table_of_today_alone_writes_no_figure(tmp_path):
  today = dict(column="a", head="l2", objective="value_iteration",
               planner="greedy", latent=64, seed=0, success=0.5,
               feasible_success=0.5, feasible_hop_fraction=1.0,
               path_ratio=1.0, heldout_success=None, seconds=10.0,
               triangle_violation_rate=0.0, asymmetry=0.0)
  beyond._write(str(tmp_path), [today])
  assert (tmp_path / "beyond.md").exists()
  assert not (tmp_path / "beyond.png").exists()
  beyond._write(str(tmp_path), [today, dict(today, planner="astar")])
  assert (tmp_path / "beyond.png").exists()


def test_every_column_builds_its_config():
  for column in beyond.COLUMNS:
    config = beyond.column_config(beyond_main.get_config, column, 1,
                                  ("plan2vec.steps=7",))
    assert (config.seed, config.plan2vec.steps) == (1, 7), column
    assert config.quiet and not config.figures
  table = beyond.column_config(beyond_main.get_config, "table_image", 0, ())
  assert (table.layout, table.obs, table.data.n_rollouts) == (
      "table", "image", 1000)
  assert table.eval.baselines == () and table.eval.closed_loop_episodes == 0
