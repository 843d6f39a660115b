"""Table 1 aggregation by hand, and the suite binary end to end (smoke)."""

import json
import os
import subprocess
import sys

import pytest

from p2v_jax.paper import tables as table1


def result(domain, obs, seed, success, **baselines):
  return {"domain": domain, "obs": obs, "seed": seed,
          "success_rate": success, "baselines": baselines}


RUNS = [result("c_maze", "image", 0, 1.0, sptm_1step=0.2, vae=0.4,
               random=0.1, oracle=0.8),
        result("c_maze", "image", 1, 0.9, sptm_1step=0.3, vae=0.2,
               random=0.0, oracle=0.7, dijkstra=1.0)]


def test_rows_mean_std_and_paper():
  rows = table1.rows(table1.cell_values(RUNS))
  by = {r["method"]: r for r in rows}
  assert [r["method"] for r in rows] == ["plan2vec", "sptm_1step",
                                         "sptm_full", "vae", "random",
                                         "oracle"]
  assert by["plan2vec"]["mean"] == pytest.approx(0.95)
  assert by["plan2vec"]["std"] == pytest.approx(0.05)
  assert by["plan2vec"]["seeds"] == [0, 1]
  assert by["plan2vec"]["paper"] == pytest.approx(0.802)
  assert by["vae"]["paper"] == pytest.approx(0.527)
  assert by["oracle"]["paper"] is None  # the paper has no image oracle
  assert by["sptm_full"]["seeds"] == [1]  # old key "dijkstra" renamed


def test_margins_ignore_ground_truth_and_full_search():
  rows = table1.rows(table1.cell_values(RUNS))
  (m,) = table1.margins(rows)
  # best non-GT 1-step rival: vae 0.3 (sptm_1step 0.25, random 0.05)
  assert m["best_baseline"] == "vae"
  assert m["margin"] == pytest.approx(0.95 - 0.3)
  assert m["found_order"] == ["plan2vec", "vae", "sptm_1step", "random"]
  assert m["order_agrees"]
  assert m["best_passive_baseline"] == "vae"
  assert m["margin_passive"] == pytest.approx(0.95 - 0.3)
  text = table1.markdown(rows, [m])
  assert "| c_maze | image | 0.950 ± 0.050 (paper 0.802) |" in text
  assert "+0.650" in text


def test_feasible_and_closed_loop_columns_are_plan2vec_not_rivals():
  runs = [dict(r, feasible_success_rate=0.5 + 0.1 * r["seed"],
               closed_loop={"success_rate": 0.98, "episodes": 200})
          for r in RUNS]
  rows = table1.rows(table1.cell_values(runs))
  by = {r["method"]: r for r in rows}
  assert [r["method"] for r in rows][:3] == [
      "plan2vec", "plan2vec_feasible", "plan2vec_closed_loop"]
  assert by["plan2vec_feasible"]["mean"] == pytest.approx(0.55)
  assert by["plan2vec_closed_loop"]["mean"] == pytest.approx(0.98)
  (m,) = table1.margins(rows)
  assert m["best_baseline"] == "vae"  # Plan2Vec's own columns never rivals
  assert "plan2vec_closed_loop" in table1.markdown(rows, [m])


def test_margins_with_dqn_and_without():
  cells = table1.cell_values(RUNS)
  cells[("c_maze", "image", "dqn")] = {0: 0.8, 1: 0.6}
  (m,) = table1.margins(table1.rows(cells))
  assert m["best_baseline"] == "dqn"
  assert m["margin"] == pytest.approx(0.95 - 0.7)
  assert m["best_passive_baseline"] == "vae"
  assert m["margin_passive"] == pytest.approx(0.95 - 0.3)


# The suite's cells take nav.py's smoke configs, shortened further through
# --config.cell_overrides (the suite's 10-minute budget): 300 frames, and the
# sample-efficiency point is the main cell itself (the same rollout count,
# so one pipeline run serves both). Measured at these settings on open_room
# state seed 0: plan2vec 1.000, random 0.067, sptm_1step 0.433 (1000 frames,
# 400 / 250 steps: 0.983 / 0.067 / 0.25).
SHORT_CELLS = {"data.n_rollouts": 30, "local_metric.steps": 400,
               "plan2vec.steps": 250, "plan2vec.checkpoint_every": 250,
               "eval.episodes": 60, "eval.vae_steps": 50}


@pytest.mark.slow
def test_table1_smoke_end_to_end(tmp_path):
  out = tmp_path / "t1"
  cmd = [sys.executable, "-m", "experiments.table1", f"--workdir={out}",
         "--config=experiments/configs/table1_suite.py:smoke",
         "--config.layouts=open_room", "--config.obs=state",
         "--config.dqn=False", "--config.sample_rollouts=30",
         "--config.seeds=0", "--config.sample_seeds=0",
         "--config.cost_rollouts=30,60", "--config.cost_queries=3",
         "--config.cell_overrides=" + repr(tuple(
             f"{k}={v}" for k, v in SHORT_CELLS.items()))]
  proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900,
                        check=False,
                        cwd=os.path.dirname(os.path.dirname(__file__)))
  assert proc.returncode == 0, proc.stderr[-3000:]
  saved = json.loads(
      (out / "runs" / "open_room_state" / "seed0" / "config.json").read_text())
  assert saved["plan2vec"]["steps"] == SHORT_CELLS["plan2vec.steps"]
  assert saved["data"]["n_rollouts"] == SHORT_CELLS["data.n_rollouts"]
  # the sample-efficiency point at the main cell's rollout count is that run
  assert not (out / "runs" / "sample").exists()
  (point,) = json.loads((out / "sample_efficiency.json").read_text())
  assert (point["n_rollouts"], point["frames"]) == (30, 300)
  rows = json.loads((out / "table1.json").read_text())
  methods = {r["method"] for r in rows}
  assert {"plan2vec", "sptm_1step", "sptm_full", "vae", "random",
          "oracle"} <= methods
  for r in rows:
    assert set(r) == {"domain", "obs", "method", "seeds", "mean", "std",
                      "paper"}
  by = {r["method"]: r["mean"] for r in rows}
  assert point["success_rate"] == by["plan2vec"]
  # trained Plan2Vec far above an untrained Phi and greedy on the local
  # metric, on the same graph and test pairs (as tests/test_pipeline.py)
  assert by["plan2vec"] >= by["random"] + 0.5, by
  assert by["plan2vec"] >= by["sptm_1step"] + 0.4, by
  cost = json.loads((out / "planning_cost.json").read_text())
  assert {(r["nodes"], r["method"]) for r in cost} == {
      (n, m) for n in (300, 600)
      for m in ("plan2vec_greedy", "astar_phi", "sptm_full")}
  assert {r["edge_cost"] for r in cost} == {"unit"}
  every = json.loads((out / "planning_cost_all.json").read_text())
  assert {r["edge_cost"] for r in every} == {"unit", "score"}
  text = (out / "planning_cost.md").read_text()
  assert "unit edge costs:" in text and "score edge costs:" in text
  astar = [r for r in every if r["method"] == "astar_phi"]
  for r in astar:
    assert r["heuristic_scale"] >= r["consistent_scale"]
  # the consistent scale is exact (nan: no query with a path of cost > 0)
  exact = [r["consistent_path_cost_ratio"] for r in astar
           if r["consistent_path_cost_ratio"] == r["consistent_path_cost_ratio"]]
  assert exact and exact == pytest.approx([1.0] * len(exact))
  for name in ("fig4_vae_vs_plan2vec.png",
               "fig6_left_success_vs_plan_length.png",
               "fig6_centre_sample_efficiency.png",
               "fig6_right_planning_cost.png"):
    assert (out / "figures" / name).stat().st_size > 1000
  # a second call resumes: nothing is recomputed, the table is the same
  # (stale=reuse: a commit landing meanwhile would make the cells stale;
  # tests/test_provenance.py checks that default)
  again = subprocess.run(cmd + ["--config.stale=reuse"], capture_output=True,
                         check=False,
                         text=True, timeout=300,
                         cwd=os.path.dirname(os.path.dirname(__file__)))
  assert again.returncode == 0, again.stderr[-3000:]
  assert "running" not in again.stderr
  assert json.loads((out / "table1.json").read_text()) == rows
