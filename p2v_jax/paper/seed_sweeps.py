"""Helpers for multi-seed sweeps: overrides, resume, mean ± std tables."""

from __future__ import annotations

from collections.abc import Callable
import json
import functools
import os
from typing import Any

import ml_collections
import numpy as np

from p2v_jax import files
from p2v_jax import pipeline


def apply_overrides(config: ml_collections.ConfigDict,
                    overrides: list[str]) -> None:
  """Applies `a.b=value` strings; values parsed as JSON when they parse."""
  for item in overrides:
    key, _, raw = item.partition("=")
    if not _:
      raise ValueError(f"override {item!r} is not key=value")
    try:
      value = json.loads(raw)
    except json.JSONDecodeError:
      value = raw
    *parents, leaf = key.split(".")
    node = config
    for p in parents:
      node = node[p]
    if leaf not in node:
      raise ValueError(f"override {item!r}: unknown config key {key!r}")
    node[leaf] = type(node[leaf])(value) if not isinstance(
        node[leaf], tuple) else tuple(value)


def summarize(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
  """Mean ± std over seeds per config, for success, feasible hops and
  feasible-only success, path ratio, time."""
  out = []
  for config in dict.fromkeys(r["config"] + r["tag"] for r in rows):
    sel = [r for r in rows if r["config"] + r["tag"] == config]
    entry = {"config": config, "seeds": [r["seed"] for r in sel],
             "nodes": sel[0]["graph"]["nodes"]}
    for key, get in (
        ("success_rate", lambda r: r["success_rate"]),
        ("path_ratio", lambda r: r["path_ratio"]),
        ("total_s", lambda r: r["timings_s"]["total"]),
        ("local_metric_accuracy", lambda r: r["local_metric"]["accuracy"]),
        # ground-truth hop checks (runs older than them: NaN)
        ("feasible_hop_fraction",
         lambda r: r.get("feasible_hop_fraction", np.nan)),
        ("feasible_success_rate",
         lambda r: r.get("feasible_success_rate", np.nan)),
        # closed-loop-v1 (navigation, state input; else NaN)
        ("closed_loop_success_rate",
         lambda r: r.get("closed_loop", {}).get("success_rate", np.nan)),
    ):
      vals = np.array([get(r) for r in sel], float)
      if np.isnan(vals).all():
        continue  # measured by none of these runs
      entry[key] = {"mean": float(np.mean(vals)), "std": float(np.std(vals)),
                    "min": float(np.min(vals)), "max": float(np.max(vals))}
    for name in sel[0].get("baselines", {}):
      vals = np.array([r["baselines"][name] for r in sel], float)
      entry[f"baseline_{name}"] = {"mean": float(vals.mean()),
                                   "std": float(vals.std())}
    out.append(entry)
  return out


def markdown(summary: list[dict[str, Any]], overrides: list[str]) -> str:
  names = sorted({k[len("baseline_"):] for e in summary for k in e
                  if k.startswith("baseline_")})
  head = ["config", "nodes", "seeds", "success", "min", "feasible hops",
          "feasible-only success", "closed loop", "path_ratio", "total s",
          "lm acc"] + names
  lines = ["| " + " | ".join(head) + " |",
           "|" + "---|" * len(head)]
  for e in summary:
    fmt = lambda d: f"{d['mean']:.3f} ± {d['std']:.3f}" if d else "–"
    cells = [e["config"], str(e["nodes"]), str(len(e["seeds"])),
             fmt(e["success_rate"]), f"{e['success_rate']['min']:.3f}",
             fmt(e.get("feasible_hop_fraction")),
             fmt(e.get("feasible_success_rate")),
             fmt(e.get("closed_loop_success_rate")),
             f"{e['path_ratio']['mean']:.3f}",
             f"{e['total_s']['mean']:.1f}",
             f"{e['local_metric_accuracy']['mean']:.3f}"]
    cells += [f"{e['baseline_' + n]['mean']:.3f}" if "baseline_" + n in e
              else "" for n in names]
    lines.append("| " + " | ".join(cells) + " |")
  if overrides:
    lines.append(f"\noverrides: {' '.join(overrides)}")
  return "\n".join(lines)


def run_sweep(sweep: ml_collections.ConfigDict, workdir: str, get_config,
              make_dataset, make_heldout=None,
              log: Callable[[str], None] = print) -> list[dict[str, Any]]:
  """Runs every (sweep.configs entry, seed) of a sweep config
  (experiments/configs/sweep.py) in WORKDIR/<config><tag>/seed<k>,
  reading finished runs back; writes WORKDIR/summary<tag>.json and returns
  its summary (see `summarize`). `get_config` is the get_config of
  experiments/configs/<sweep.module>.py."""
  rows = []
  for arg in sweep.configs:
    for seed in sweep.seeds:
      config = get_config(arg)
      config.seed, config.quiet = seed, True
      apply_overrides(config, list(sweep.overrides))
      name = (arg or sweep.module).replace(",", "_")
      run_dir = os.path.join(workdir, name + sweep.tag, f"seed{seed}")
      results = files.reuse_or_run(
          os.path.join(run_dir, "results.json"),
          functools.partial(pipeline.train_and_evaluate, config, run_dir,
                            make_dataset, make_heldout=make_heldout),
          write=False)
      rows.append(dict(results, config=name, tag=sweep.tag))
      log(f"{name}{sweep.tag} seed {seed}: success "
          f"{results['success_rate']:.3f} path_ratio "
          f"{results['path_ratio']:.3f} total "
          f"{results['timings_s']['total']:.1f}s")
  summary = summarize(rows)
  files.write_json(os.path.join(workdir, f"summary{sweep.tag}.json"),
                   {"rows": rows, "summary": summary})
  return summary
