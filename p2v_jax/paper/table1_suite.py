"""The Table 1 suite: every layout x observation x seed, the DQN sample-
efficiency sweep and the planning-cost sweep, resumable, into one folder.

  DIR/runs/<layout>_<obs>/seed<k>/      one pipeline run each (results.json)
  DIR/runs/sample/open_room_state_n<R>/seed<k>/   Plan2Vec at R rollouts
  DIR/runs/dqn/<name>.json              one DQN run each
  DIR/table1.json, table1.md, sample_efficiency.json, planning_cost.json
  DIR/planning_cost_all.json, .md       planning cost under every edge cost
  DIR/figures/                          Fig. 4, Fig. 6 left / centre / right

What to run comes from one config (experiments/configs/table1_suite.py).
A finished piece (its results file exists) is read back, not recomputed,
so a killed suite started again with the same command resumes; a finished
cell (results.json, DQN json) records the commit and config it was made
with, and one that differs from the current ones (or records none) is
stale: `config.stale` says whether to stop ("error"), delete and rerun it
("rerun") or reuse it knowingly ("reuse"). The data generator and the DQN
trainer come in as callables: this package never imports mujoco.
"""

from __future__ import annotations

from collections.abc import Callable
import os
import shutil
import sys
import time
from typing import Any

import numpy as np

from p2v_jax import files
from p2v_jax import pipeline
from p2v_jax.paper import seed_sweeps
from p2v_jax.eval import planning_cost
from p2v_jax.paper import tables as table_lib

# dqn_fn(layout, n_rollouts, seed, workdir, obs=..., **config.dqn_options)
#   -> {"success_rate", ...}
DqnFn = Callable[..., dict[str, Any]]
STALE = ("error", "rerun", "reuse")


class StaleCellError(ValueError):
  """A finished cell was made by another commit or config."""


def _log(msg: str) -> None:
  print(f"[table1] {msg}", file=sys.stderr, flush=True)


class Suite:
  """Runs the pieces of a suite config into `workdir` (module docstring).

  Args:
    spec: the suite's config (experiments/configs/table1_suite.py).
    workdir: the output folder.
    get_config: "<layout>_<obs>[,smoke]" -> a pipeline config.
    make_dataset, make_heldout: the pipeline's dataset factories.
    dqn_fn: the DQN baseline run (DqnFn), or None to skip DQN.
  """

  def __init__(self, spec, workdir: str, get_config, make_dataset,
               make_heldout, dqn_fn: DqnFn | None):
    if spec.stale not in STALE:
      raise ValueError(f"config.stale must be one of {STALE}, got "
                       f"{spec.stale!r}")
    self.spec, self.workdir = spec, workdir
    self.get_config, self.make_dataset = get_config, make_dataset
    self.make_heldout, self.dqn_fn = make_heldout, dqn_fn
    self.start = time.perf_counter()
    self.commit = files.git_commit()["commit"]
    self.fresh = set()  # results files this suite wrote (never stale)

  def reusable(self, found: dict[str, Any], path: str, config,
               folders: tuple[str, ...]) -> bool:
    """Whether the finished cell `found` (read from `path`) made with
    `config` may be reused; under stale="rerun" a stale one's `path` and
    `folders` are deleted first and False is returned."""
    if path in self.fresh:
      return True
    differs = files.provenance_differences(found, config, self.commit)
    if not differs:
      return True
    what = "; ".join(differs)
    if self.spec.stale == "reuse":
      _log(f"{path}: reusing a stale cell ({what})")
      return True
    if self.spec.stale == "error":
      raise StaleCellError(
          f"{path}: stale cell ({what}); delete it, or set "
          f"--config.stale=rerun to recompute or --config.stale=reuse to "
          f"keep it")
    _log(f"{path}: stale cell ({what}), deleted to run again")
    for folder in folders:
      shutil.rmtree(folder, ignore_errors=True)
    if os.path.exists(path):
      os.unlink(path)
    return False

  def config(self, layout: str, obs: str, seed: int, n_rollouts=None):
    config = self.get_config(f"{layout}_{obs}" +
                             (",smoke" if self.spec.smoke else ""))
    config.seed, config.quiet, config.figures = seed, True, True
    config.eval.baselines = tuple(self.spec.baselines)
    seed_sweeps.apply_overrides(config, list(self.spec.cell_overrides))
    if n_rollouts is not None:
      config.data.n_rollouts = n_rollouts
    return config

  def pipeline_run(self, config, workdir: str, label: str) -> dict[str, Any]:
    path = os.path.join(workdir, "results.json")

    def run():
      t0 = time.perf_counter()
      _log(f"{label}: running ...")
      results = pipeline.train_and_evaluate(
          config, workdir, self.make_dataset, make_heldout=self.make_heldout)
      self.fresh.add(path)
      _log(f"{label}: success {results['success_rate']:.3f} in "
           f"{time.perf_counter() - t0:.0f}s (suite "
           f"{time.perf_counter() - self.start:.0f}s)")
      return results

    def is_current(done):
      if not self.reusable(done, path, config, (workdir,)):
        return False
      if path not in self.fresh:
        _log(f"{label}: done before (success {done['success_rate']:.3f})")
      return True

    return files.reuse_or_run(path, run, is_current, write=False)

  def main_cells(self) -> list[dict[str, Any]]:
    s = self.spec
    todo = [(d, o, k) for d in s.layouts for o in s.obs for k in s.seeds]
    out = []
    for i, (d, o, k) in enumerate(todo):
      out.append(self.pipeline_run(
          self.config(d, o, k),
          os.path.join(self.workdir, "runs", f"{d}_{o}", f"seed{k}"),
          f"cell {i + 1}/{len(todo)} {d} {o} seed {k}"))
    return out

  def dqn_run(self, layout: str, n_rollouts: int, seed: int,
              obs: str = "state") -> dict:
    name = (f"{layout}_n{n_rollouts}_seed{seed}" if obs == "state" else
            f"{layout}_{obs}_n{n_rollouts}_seed{seed}")
    path = os.path.join(self.workdir, "runs", "dqn", name + ".json")
    folder = os.path.join(self.workdir, "runs", "dqn", name)
    options = dict(self.spec.dqn_options)
    config = dict(layout=layout, n_rollouts=n_rollouts, seed=seed, obs=obs,
                  **options)

    def run():
      t0 = time.perf_counter()
      _log(f"dqn {name}: running ...")
      row = self.dqn_fn(layout, n_rollouts, seed, folder, obs=obs, **options)
      self.fresh.add(path)
      _log(f"dqn {name}: success {row['success_rate']:.3f}")
      return dict(row, domain=layout, n_rollouts=n_rollouts, seed=seed,
                  obs=obs, seconds=round(time.perf_counter() - t0, 1),
                  **files.provenance(config))

    return files.reuse_or_run(
        path, run, lambda done: self.reusable(done, path, config, (folder,)))

  def dqn_cells(self) -> list[dict[str, Any]]:
    """DQN with as many env steps as the dataset has frames, per (layout,
    obs): on images it sees the local metric's conv features."""
    if not (self.spec.dqn and self.dqn_fn):
      return []
    out = []
    for d in self.spec.layouts:
      for o in self.spec.obs:
        n = self.config(d, o, 0).data.n_rollouts
        for k in self.spec.seeds:
          row = self.dqn_run(d, n, k, obs=o)
          out.append({"domain": d, "obs": o, "seed": k,
                      "success_rate": row["success_rate"]})
    return out

  def sample_efficiency(self) -> list[dict[str, Any]]:
    s = self.spec
    rows = []
    for n in s.sample_rollouts:
      for k in s.sample_seeds:
        config = self.config("open_room", "state", k, n_rollouts=n)
        frames = n * config.data.rollout_len
        folder = os.path.join(self.workdir, "runs", "sample",
                              f"open_room_state_n{n}", f"seed{k}")
        if (n == self.config("open_room", "state", k).data.n_rollouts
            and k in s.seeds and "open_room" in s.layouts):
          # the main cell's run is this run
          folder = os.path.join(self.workdir, "runs", "open_room_state",
                                f"seed{k}")
        r = self.pipeline_run(
            config, folder, f"sample efficiency plan2vec {n} rollouts seed "
            f"{k}")
        rows.append({"method": "plan2vec", "n_rollouts": n, "frames": frames,
                     "seed": k, "success_rate": r["success_rate"]})
        if s.dqn and self.dqn_fn:
          row = self.dqn_run("open_room", n, k)
          rows.append({"method": "dqn", "n_rollouts": n, "frames": frames,
                       "seed": k, "success_rate": row["success_rate"]})
    table_lib.dump(os.path.join(self.workdir, "sample_efficiency.json"), rows)
    return rows

  def planning_cost(self) -> list[dict[str, Any]]:
    """Graphs of growing size with the open_room state seed-0 run's local
    metric and Phi (trained on its own dataset), searched under each of
    `spec.cost_edges`; returns the rows of the first."""
    s = self.spec
    all_path = os.path.join(self.workdir, "planning_cost_all.json")
    found = (planning_cost.renamed_rows(files.read_json(all_path))
             if os.path.exists(all_path) else [])
    rows = [r for r in found if "edge_cost" in r]
    config = self.config("open_room", "state", s.seeds[0])
    run_dir = os.path.join(self.workdir, "runs", "open_room_state",
                           f"seed{s.seeds[0]}")
    self.pipeline_run(config, run_dir, "planning-cost source run")
    trained = pipeline.load_trained(config, run_dir)
    main = lambda: [r for r in rows if r["edge_cost"] == s.cost_edges[0]]
    for n in s.cost_rollouts:
      data_config = self.config("open_room", "state", 1000 + n, n_rollouts=n)
      nodes = n * data_config.data.rollout_len
      have = {r["edge_cost"] for r in rows if r["nodes"] == nodes}
      if have >= set(s.cost_edges):
        continue
      rows = [r for r in rows if r["nodes"] != nodes]
      ds = self.make_dataset(data_config)
      rows += planning_cost.measure(
          config, trained, ds, queries=s.cost_queries,
          num_candidates=s.cost_candidates, seed=config.eval.seed,
          edge_costs=s.cost_edges, log=_log)
      table_lib.dump(all_path, rows)  # after each size: resumable
      table_lib.dump(os.path.join(self.workdir, "planning_cost.json"),
                     main())
    table_lib.dump(os.path.join(self.workdir, "planning_cost.json"), main())
    files.write_text(os.path.join(self.workdir, "planning_cost.md"),
                               planning_cost.markdown(rows))
    return main()

  def figures(self, runs, sample_rows, cost_rows) -> None:
    from p2v_jax.plots import paper_figures as figs  # pylint: disable=import-outside-toplevel
    out = os.path.join(self.workdir, "figures")
    panels = []
    for d in self.spec.layouts:
      folder = os.path.join(self.workdir, "runs", f"{d}_state",
                            f"seed{self.spec.seeds[0]}")
      vae_path = os.path.join(folder, "vae_embedding.npy")
      if os.path.exists(vae_path):
        with np.load(os.path.join(folder, "dataset.npz")) as f:
          pos = f["pos"]
        panels.append({"domain": d, "pos": pos, "vae": np.load(vae_path),
                       "plan2vec": np.load(os.path.join(folder,
                                                        "embedding.npy"))})
    if panels:
      figs.embeddings_vae_vs_plan2vec(
          os.path.join(out, "fig4_vae_vs_plan2vec.png"), panels)
    for r in runs:
      if r["domain"] == "open_room" and r["obs"] == "state" and r[
          "seed"] == self.spec.seeds[0]:
        by_length = {"plan2vec": r["success_by_plan_length"]}
        by_length.update(r.get("baselines_by_plan_length", {}))
        figs.success_vs_plan_length(
            os.path.join(out, "fig6_left_success_vs_plan_length.png"),
            by_length, "open_room state, seed 0")
    if sample_rows:
      figs.sample_efficiency(
          os.path.join(out, "fig6_centre_sample_efficiency.png"),
          sample_rows)
    if cost_rows:
      figs.planning_cost(os.path.join(out, "fig6_right_planning_cost.png"),
                         cost_rows)

  def run(self) -> list[dict[str, Any]]:
    os.makedirs(self.workdir, exist_ok=True)
    runs = self.main_cells()
    dqn = self.dqn_cells()
    cells = table_lib.cell_values(runs)
    for r in dqn:
      cells.setdefault((r["domain"], r["obs"], "dqn"), {})[r["seed"]] = r[
          "success_rate"]
    table = table_lib.rows(cells)
    margin_rows = table_lib.margins(table)
    table_lib.dump(os.path.join(self.workdir, "table1.json"), table)
    files.write_text(os.path.join(self.workdir, "table1.md"),
                               table_lib.markdown(table, margin_rows))
    extra = {k: _extra_metrics(runs, k) for k in
             ("rank_correlation", "spl", "path_ratio")}
    table_lib.dump(os.path.join(self.workdir, "table1_metrics.json"),
                   {"margins": margin_rows, **extra,
                    "vae": [{"domain": r["domain"], "obs": r["obs"],
                             "seed": r["seed"], **r["vae"]}
                            for r in runs if "vae" in r]})
    sample_rows = self.sample_efficiency() if self.spec.sample_rollouts \
        else []
    cost_rows = self.planning_cost() if self.spec.cost_rollouts else []
    self.figures(runs, sample_rows, cost_rows)
    _log(f"done in {time.perf_counter() - self.start:.0f}s: "
         f"{os.path.join(self.workdir, 'table1.md')}")
    return table


def _extra_metrics(runs, key: str) -> list[dict[str, Any]]:
  """Mean and per-seed values of one results.json key per (domain, obs)."""
  by = {}
  for r in runs:
    if key in r:
      by.setdefault((r["domain"], r["obs"]), []).append(r[key])
  return [{"domain": d, "obs": o, "mean": float(np.mean(v)),
           "values": [float(x) for x in v]} for (d, o), v in by.items()]
