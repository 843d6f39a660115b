"""Heads x objectives x planners on the hard columns (`experiments.beyond`).

For every column and seed the local metric and the graph are trained once
(WORKDIR/<column>/seed<k>/base, the pipeline stopped after its graph
stage); every (head, objective) then trains its own Phi in
WORKDIR/<column>/seed<k>/<head>-<objective>, starting from a copy of the
base's dataset, local metric and graph, and is scored by every planner on
the same test pairs (results.json's `planners`). A finished run is read
back, not recomputed, so the command resumes.

A row's `seconds` is the wall time of that method end to end: the base's
data, local-metric and graph stages, the run's Phi training and the
planner's own planning time (the shared stages counted in full for every
method, as a user running just that method would pay them).

The OGBench columns are executed instead: the base also trains the
controller, and each planner drives the agent in OGBench's simulator on its
5 tasks (beyond_executed.py, which says what feasible-only success and path
ratio mean there).
"""

from __future__ import annotations

from collections.abc import Callable
import functools
import json
import os
from typing import Any

import ml_collections
import numpy as np

from p2v_jax import files
from p2v_jax import pipeline
from p2v_jax.paper import beyond_executed
from p2v_jax.paper import seed_sweeps
from p2v_jax.plots import beyond_figure

# name -> (experiments/configs module, its get_config arg, overrides, the
# results key scored as success)
COLUMNS = {
    "streetlearn_medium": ("streetlearn", "medium", (), "success_rate"),
    "rope": ("rope", "", (), "success_rate"),
    "image_1000_heldout": ("nav", "c_maze_image", ("data.n_rollouts=100",),
                           "success_rate"),
    "four_rooms_image": ("nav", "four_rooms_image", (), "success_rate"),
    # Table 1's columns from images (10 000 frames): where a loss or planner
    # that wins on four rooms is checked on Table 1
    "table_image": ("nav", "table_image", (), "success_rate"),
    "c_maze_image": ("nav", "c_maze_image", (), "success_rate"),
    "open_room_image": ("nav", "open_room_image", (), "success_rate"),
    "c_maze_state_smoke": ("nav", "c_maze_state,smoke", (), "success_rate"),
    # executed in OGBench's simulator (beyond_executed.py)
    "ogbench_giant_stitch": ("ogbench", "pointmaze-giant-stitch-v0", (),
                             "success_rate"),
    "ogbench_teleport": ("ogbench", "pointmaze-teleport-navigate-v0", (),
                         "success_rate"),
    "ogbench_medium_smoke": ("ogbench", "pointmaze-medium-navigate-v0,smoke",
                             ("eval.episodes_per_task=1",), "success_rate"),
}

TODAY = ("l2", "value_iteration", "greedy")
SHARED = ("dataset.npz", "heldout.npz", "graph.npz")
SHARED_STAGES = ("data", "local_metric", "graph")

GetConfig = Callable[[str, str], ml_collections.ConfigDict]


def is_executed(column: str) -> bool:
  """Whether `column`'s planners drive an agent in a simulator
  (beyond_executed.py) rather than walk the learned graph."""
  return COLUMNS[column][0] == "ogbench"


def column_config(get_config: GetConfig, column: str, seed: int,
                  overrides: tuple[str, ...]) -> ml_collections.ConfigDict:
  """The column's pipeline config for `seed`: no baselines, no closed
  loop, no figures (what every beyond run shares)."""
  if column not in COLUMNS:
    raise ValueError(f"unknown column {column!r}; one of {sorted(COLUMNS)}")
  module, arg, column_overrides, _ = COLUMNS[column]
  config = get_config(module, arg)
  config.seed, config.quiet, config.figures = seed, True, False
  if is_executed(column):
    beyond_executed.column_config(config)
  else:
    config.eval.baselines = ()
    config.eval.closed_loop_episodes = 0
  seed_sweeps.apply_overrides(config, list(column_overrides) +
                              list(overrides))
  return config


def _share(base: str, run_dir: str) -> None:
  """Copies (hard-links where it can) the base's data, graph and local
  metric into a new run folder, so the pipeline restores them."""
  files.share_files(base, run_dir, SHARED,
                    (os.path.join("checkpoints", "local_metric"),))


def base_run(config, base: str, make_dataset, log) -> dict[str, float]:
  """The shared stages of one column and seed; their timings, kept in
  base/timings.json from the first time they ran."""
  def run():
    partial = pipeline.train_and_evaluate(
        config, base, make_dataset, stop_after="graph")
    timings = {k: partial["timings_s"][k] for k in SHARED_STAGES}
    log(f"  base {base}: {timings}")
    return timings
  return files.reuse_or_run(os.path.join(base, "timings.json"), run)


def _base(column: str, config, base: str, make_dataset,
          log) -> dict[str, float]:
  if is_executed(column):
    return beyond_executed.base_run(config, base, log)
  return base_run(config, base, make_dataset, log)


def run_combination(config, base: str, run_dir: str, make_dataset,
                    make_heldout, head: str, objective: str,
                    planners: tuple[str, ...],
                    latent: int | None = None,
                    executed: bool = False) -> dict[str, Any]:
  """One (head, objective) Phi on the base's graph, scored by `planners`
  (`executed`: in the simulator, beyond_executed.run_combination)."""
  config = ml_collections.ConfigDict(config.to_dict())
  config.plan2vec.head, config.plan2vec.objective = head, objective
  if latent is not None:
    config.plan2vec.latent = latent
  if head == "iqe" and config.plan2vec.latent % config.plan2vec.iqe_component:
    config.plan2vec.iqe_component = config.plan2vec.latent  # one component
  if executed:
    return beyond_executed.run_combination(config, base, run_dir,
                                           tuple(planners))
  config.eval.planner = planners[0]
  config.eval.planners = tuple(planners)
  _share(base, run_dir)
  return files.reuse_or_run(
      os.path.join(run_dir, "results.json"),
      functools.partial(pipeline.train_and_evaluate, config, run_dir,
                        make_dataset, make_heldout=make_heldout),
      write=False)


def rows_of(results: dict[str, Any], column: str, seed: int, head: str,
            objective: str, base_seconds: float,
            latent: int) -> list[dict[str, Any]]:
  """One row per planner of one finished run."""
  key = COLUMNS[column][3]
  train = base_seconds + results["timings_s"]["plan2vec"]
  out = []
  for planner, scores in results["planners"].items():
    out.append(dict(column=column, head=head, objective=objective,
                    planner=planner, seed=seed, latent=latent,
                    success=scores[key],
                    feasible_success=scores["feasible_success_rate"],
                    feasible_hop_fraction=scores["feasible_hop_fraction"],
                    path_ratio=scores["path_ratio"],
                    heldout_success=scores.get("heldout_success_rate"),
                    seconds=round(train + scores["seconds"], 3),
                    triangle_violation_rate=results["head"][
                        "triangle_violation_rate"],
                    asymmetry=results["head"]["asymmetry"]))
  return out


def aggregate(per_seed: list[dict[str, Any]]) -> list[dict[str, Any]]:
  """Mean over seeds of each (column, head, objective, planner, latent):
  the rows of beyond.json."""
  groups: dict[tuple, list[dict[str, Any]]] = {}
  for row in per_seed:
    key = (row["column"], row["head"], row["objective"], row["planner"],
           row["latent"])
    groups.setdefault(key, []).append(row)
  out = []
  for (column, head, objective, planner, latent), rows in groups.items():
    mean = lambda k, rows=rows: _mean([r[k] for r in rows])
    out.append(dict(
        column=column, head=head, objective=objective, planner=planner,
        latent=latent, seeds=[r["seed"] for r in rows],
        success=mean("success"), feasible_success=mean("feasible_success"),
        success_per_seed=[r["success"] for r in rows],
        feasible_success_per_seed=[r["feasible_success"] for r in rows],
        feasible_hop_fraction=mean("feasible_hop_fraction"),
        path_ratio=mean("path_ratio"), seconds=mean("seconds"),
        heldout_success=mean("heldout_success"),
        triangle_violation_rate=mean("triangle_violation_rate"),
        asymmetry=mean("asymmetry"),
        today=(head, objective, planner) == TODAY))
  return out


def _mean(values: list) -> float | None:
  """The mean of the finite values; None (JSON null) when there are none."""
  finite = [float(v) for v in values if v is not None and np.isfinite(v)]
  return float(np.mean(finite)) if finite else None


def best_combination(rows: list[dict[str, Any]]) -> tuple[str, str, str]:
  """(head, objective, planner) of the highest mean feasible-only success
  over the columns (every column must have it)."""
  columns = {r["column"] for r in rows}
  scores: dict[tuple, list[float]] = {}
  for r in rows:
    scores.setdefault((r["head"], r["objective"], r["planner"]), []).append(
        r["feasible_success"])
  complete = {k: float(np.mean(v)) for k, v in scores.items()
              if len(v) == len(columns)}
  return max(complete, key=complete.get)


def run_beyond(sweep: ml_collections.ConfigDict, workdir: str,
               get_config: GetConfig, make_dataset, make_heldout=None,
               log: Callable[[str], None] = print) -> list[dict[str, Any]]:
  """Every column x seed x (head, objective) x planner of `sweep`
  (experiments/configs/beyond.py), then the latent sweep of the best
  combination; writes WORKDIR/beyond.json (rows, see `aggregate`),
  WORKDIR/beyond_per_seed.json, WORKDIR/beyond.md and WORKDIR/beyond.png
  (the gains as a heat map, plots/beyond_figure.py), and returns the rows.
  """
  per_seed = []
  default_latent = {}
  for column in sweep.columns:
    for seed in sweep.seeds:
      config = column_config(get_config, column, seed, tuple(sweep.overrides))
      default_latent[column] = config.plan2vec.latent
      root = os.path.join(workdir, column, f"seed{seed}")
      base = os.path.join(root, "base")
      base_seconds = sum(_base(column, config, base, make_dataset,
                               log).values())
      for head, objective in sweep.combinations:
        run_dir = os.path.join(root, f"{head}-{objective}")
        results = run_combination(config, base, run_dir, make_dataset,
                                  make_heldout, head, objective,
                                  tuple(sweep.planners),
                                  executed=is_executed(column))
        rows = rows_of(results, column, seed, head, objective, base_seconds,
                       config.plan2vec.latent)
        per_seed.extend(rows)
        log(f"{column} seed {seed} {head}-{objective}: " + ", ".join(
            f"{r['planner']} {r['success']:.3f}/{r['feasible_success']:.3f}"
            for r in rows))
      _write(workdir, per_seed)
  rows = aggregate(per_seed)
  if sweep.latents and rows:
    head, objective, planner = best_combination(rows)
    log(f"latent sweep of {head}-{objective}-{planner}")
    for column in sweep.columns:
      for seed in sweep.latent_seeds:
        config = column_config(get_config, column, seed,
                               tuple(sweep.overrides))
        root = os.path.join(workdir, column, f"seed{seed}")
        base = os.path.join(root, "base")
        base_seconds = sum(_base(column, config, base, make_dataset,
                                 log).values())
        for latent in sweep.latents:
          if latent == default_latent[column]:
            continue  # the main grid's run
          run_dir = os.path.join(root, f"{head}-{objective}-latent{latent}")
          results = run_combination(config, base, run_dir, make_dataset,
                                    make_heldout, head, objective,
                                    (planner,), latent,
                                    executed=is_executed(column))
          per_seed.extend(rows_of(results, column, seed, head, objective,
                                  base_seconds, latent))
    rows = aggregate(per_seed)
  _write(workdir, per_seed)
  return rows


def merge(workdir: str, sources: list[str]) -> list[dict[str, Any]]:
  """One table from finished (or partly finished) beyond folders: every
  finished run under SOURCE/<column>/seed<k>/ read back (its results.json
  and its base's timings.json) and written to WORKDIR as by `run_beyond`;
  nothing is run. A run found twice (the same column, seed, head, objective
  and latent) is refused: its rows would count twice in the means."""
  per_seed = []
  seen: dict[tuple, str] = {}  # a run's key -> its results.json
  for source in sources:
    if not os.path.isdir(source):
      raise ValueError(f"{source}: missing (not a beyond folder)")
    for column in sorted(os.listdir(source)):
      if column not in COLUMNS:
        continue
      for seed_dir in sorted(os.listdir(os.path.join(source, column))):
        root = os.path.join(source, column, seed_dir)
        timings = os.path.join(root, "base", "timings.json")
        if not os.path.exists(timings):
          continue
        base_seconds = sum(files.read_json(timings).values())
        for run in sorted(os.listdir(root)):
          path = os.path.join(root, run, "results.json")
          if run == "base" or not os.path.exists(path):
            continue
          results = files.read_json(path)
          seed, phi = results["config"]["seed"], results["config"]["plan2vec"]
          key = (column, seed, phi["head"], phi["objective"], phi["latent"])
          if key in seen:
            raise ValueError(
                f"{path}: the same run as {seen[key]} (column, seed, head, "
                "objective, latent); merge each run once")
          seen[key] = path
          per_seed.extend(rows_of(results, column, seed, phi["head"],
                                  phi["objective"], base_seconds,
                                  phi["latent"]))
  if not per_seed:
    raise ValueError(f"no finished beyond run under {sources}")
  _write(workdir, per_seed)
  return aggregate(per_seed)


def _write(workdir: str, per_seed: list[dict[str, Any]]) -> None:
  rows = aggregate(per_seed)
  files.write_json(os.path.join(workdir, "beyond_per_seed.json"), per_seed)
  files.write_json(os.path.join(workdir, "beyond.json"), rows)
  files.write_text(os.path.join(workdir, "beyond.md"), markdown(rows))
  columns, cells = gains(rows)
  if cells:  # something to compare with today's row
    today = {r["column"]: r["feasible_success"] for r in rows if r["today"]}
    beyond_figure.plot_beyond(
        os.path.join(workdir, "beyond.png"), columns, today, cells,
        f">= {SWITCH_POINTS:g} points at <= {SWITCH_SECONDS_RATIO:g}x its time")


def _fmt(v: float) -> str:
  return "–" if v is None or not np.isfinite(v) else f"{v:.3f}"


def verdict(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
  """Per column: today's row against the row of highest feasible-only
  success at the default latent over the same seeds (ties: the faster),
  the gain in points and the wall-time ratio."""
  out = []
  for column in dict.fromkeys(r["column"] for r in rows):
    mine = [r for r in rows if r["column"] == column]
    today = [r for r in mine if r["today"]]
    if not today:
      continue
    today = today[0]
    # the same latent and the same seeds as today's row
    main = [r for r in mine if r["latent"] == today["latent"]
            and sorted(r["seeds"]) == sorted(today["seeds"])]
    best = min(main, key=lambda r: (-r["feasible_success"], r["seconds"]))
    out.append(dict(
        column=column, seeds=today["seeds"],
        today_success=today["success"],
        today_feasible_success=today["feasible_success"],
        today_seconds=today["seconds"],
        best=dict(head=best["head"], objective=best["objective"],
                  planner=best["planner"]),
        best_success=best["success"],
        best_feasible_success=best["feasible_success"],
        best_seconds=best["seconds"],
        gain_points=round(100 * (best["feasible_success"]
                                 - today["feasible_success"]), 1),
        seconds_ratio=round(best["seconds"] / today["seconds"], 2)))
  return out


SWITCH_POINTS = 5.0  # the bar: feasible-only gain on every column
SWITCH_SECONDS_RATIO = 2.0  # at most this times today's wall time


def gains(rows: list[dict[str, Any]]) -> tuple[list[str], dict]:
  """Every (head, objective, planner) against today's row, column by column.

  Only rows at today's latent and seeds are compared. Returns (columns, the
  columns with a today's row in table order; {combination: {column:
  {"gain": points of feasible-only success over today, "ratio": wall time
  over today's, "qualifies": the gain clears the switch bar there}}}),
  today's own combination left out; a combination not measured on a column
  has no entry for it."""
  today = {r["column"]: r for r in rows if r["today"]}
  cells: dict[tuple, dict[str, dict[str, float]]] = {}
  for r in rows:
    t = today.get(r["column"])
    combo = (r["head"], r["objective"], r["planner"])
    if (t is None or combo == TODAY or r["latent"] != t["latent"]
        or sorted(r["seeds"]) != sorted(t["seeds"])):
      continue
    gain = round(100 * (r["feasible_success"] - t["feasible_success"]), 1)
    ratio = round(r["seconds"] / t["seconds"], 2)
    cells.setdefault(combo, {})[r["column"]] = dict(
        gain=gain, ratio=ratio, qualifies=bool(
            gain >= SWITCH_POINTS and ratio <= SWITCH_SECONDS_RATIO))
  return list(today), cells


def default_switch(rows: list[dict[str, Any]]) -> dict[str, Any]:
  """Whether one (head, objective, planner) wins on every column.

  A combination qualifies when, on every column of `rows`, its row at
  today's latent and seeds beats today's row by >= SWITCH_POINTS of
  feasible-only success at <= SWITCH_SECONDS_RATIO of its wall time.
  Returns {"winner": (head, objective, planner) or None, "columns": [...],
  "candidates": [{"combination", "gains", "ratios", "qualifies"}, ...]}
  (candidates: combinations measured on every column, best mean gain
  first)."""
  columns, cells = gains(rows)
  candidates = []
  for combo, by_column in cells.items():
    if len(by_column) != len(columns):
      continue
    candidates.append(dict(
        combination=list(combo),
        gains={c: by_column[c]["gain"] for c in columns},
        ratios={c: by_column[c]["ratio"] for c in columns},
        qualifies=all(by_column[c]["qualifies"] for c in columns)))
  candidates.sort(key=lambda c: -float(np.mean(list(c["gains"].values()))))
  winners = [c for c in candidates if c["qualifies"]]
  return dict(winner=tuple(winners[0]["combination"]) if winners else None,
              columns=columns, candidates=candidates)


def markdown(rows: list[dict[str, Any]]) -> str:
  """The verdict per column, then one table per column: success,
  feasible-only success, path ratio and seconds of every combination,
  today's row in bold, best feasible first."""
  out = [("| column | seeds | today: success / feasible-only | best "
          "(head, objective, planner) | its success / feasible-only | gain "
          "(points) | wall-time ratio |"), "|---|---|---|---|---|---|---|"]
  for v in verdict(rows):
    b = v["best"]
    out.append(
        f"| {v['column']} | {len(v['seeds'])} | "
        f"{_fmt(v['today_success'])} / {_fmt(v['today_feasible_success'])} | "
        f"{b['head']}, {b['objective']}, {b['planner']} | "
        f"{_fmt(v['best_success'])} / {_fmt(v['best_feasible_success'])} | "
        f"{v['gain_points']:+.1f} | {v['seconds_ratio']:.2f} |")
  out.append("")
  switch = default_switch(rows)
  if switch["winner"] is None:
    out.append(f"Default switch: none. No combination measured on every "
               f"column gains >= {SWITCH_POINTS:g} points of feasible-only "
               f"success on each at <= {SWITCH_SECONDS_RATIO:g}x wall time.")
  else:
    names = switch["columns"]
    out.append("Default switch: " + ", ".join(switch["winner"]) + " wins on "
               f"every column of this table ({len(names)}: "
               + ", ".join(names) + ").")
  if switch["candidates"]:
    out += ["", "| combination | " + " | ".join(
        f"{c}: gain (ratio)" for c in switch["columns"]) + " |",
            "|---" * (1 + len(switch["columns"])) + "|"]
    for c in switch["candidates"][:5]:
      out.append("| " + ", ".join(c["combination"]) + " | " + " | ".join(
          f"{c['gains'][col]:+.1f} ({c['ratios'][col]:.2f})"
          for col in switch["columns"]) + " |")
  out.append("")
  for column in dict.fromkeys(r["column"] for r in rows):
    mine = sorted((r for r in rows if r["column"] == column),
                  key=lambda r: (-r["feasible_success"], r["seconds"]))
    out += [f"### {column}", "",
            ("| head | objective | planner | latent | seeds | success | "
             "feasible-only success | feasible hops | path ratio | seconds | "
             "triangle violations | asymmetry |"),
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in mine:
      name = f"{r['head']} | {r['objective']} | {r['planner']}"
      if r["today"]:
        name = f"**{r['head']}** | **{r['objective']}** | **{r['planner']}**"
      out.append(
          f"| {name} | {r['latent']} | {len(r['seeds'])} | "
          f"{_fmt(r['success'])} | {_fmt(r['feasible_success'])} | "
          f"{_fmt(r['feasible_hop_fraction'])} | {_fmt(r['path_ratio'])} | "
          f"{r['seconds']:.0f} | {_fmt(r['triangle_violation_rate'])} | "
          f"{_fmt(r['asymmetry'])} |")
    out.append("")
  return "\n".join(out)


def read_rows(path: str) -> list[dict[str, Any]]:
  """beyond.json's rows, checked for the stable keys."""
  with open(path) as f:
    rows = json.load(f)
  need = {"column", "head", "objective", "planner", "seeds", "success",
          "feasible_success", "seconds"}
  if not isinstance(rows, list) or any(need - set(r) for r in rows):
    raise ValueError(f"{path}: not a beyond.json (a list of rows with "
                     f"{sorted(need)})")
  return rows
