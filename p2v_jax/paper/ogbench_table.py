"""The OGBench table: Plan2Vec's success beside the peers' published numbers.

Rows are OGBench PointMaze datasets; our cell is the mean +- std over the
seeds found (each seed's success is the mean over the env's 5 evaluation
tasks), from the results.json files of `experiments.run` workdirs. Peer
cells are published success rates (%), each with its source; no peer
number here was produced by this project.
"""

from __future__ import annotations

import collections
import json
import os

import numpy as np

OGBENCH = ("OGBench paper (Park, Frans, Eysenbach, Levine, ICLR 2025, "
           "arXiv 2410.20092), 8 seeds, as reproduced in SAW (Zhou & Kao) "
           "Table 1")
ALPS = ("ALPS (Laplacian representations for decision-time planning, ICML "
        "2026, arXiv 2602.05031)")
DEFAULT_COVERAGE = 0.5  # experiments/configs/ogbench.py graph.coverage
PEER_METHODS = ("GCBC", "GCIVL", "GCIQL", "QRL", "CRL", "HIQL", "ALPS")

# dataset -> method -> (success %, source)
PEERS = {
    "pointmaze-medium-navigate-v0": {
        "GCBC": (9, OGBENCH), "GCIVL": (63, OGBENCH), "GCIQL": (53, OGBENCH),
        "QRL": (82, OGBENCH), "CRL": (29, OGBENCH), "HIQL": (79, OGBENCH)},
    "pointmaze-large-navigate-v0": {
        "GCBC": (29, OGBENCH), "GCIVL": (45, OGBENCH), "GCIQL": (34, OGBENCH),
        "QRL": (86, OGBENCH), "CRL": (39, OGBENCH), "HIQL": (58, OGBENCH)},
    "pointmaze-giant-navigate-v0": {
        "GCBC": (1, OGBENCH), "GCIVL": (0, OGBENCH), "GCIQL": (0, OGBENCH),
        "QRL": (68, OGBENCH), "CRL": (27, OGBENCH), "HIQL": (46, OGBENCH)},
    "pointmaze-large-stitch-v0": {"QRL": (84, ALPS), "ALPS": (96, ALPS)},
    "pointmaze-giant-stitch-v0": {"QRL": (50, ALPS), "ALPS": (98, ALPS),
                                  "HIQL": (0, OGBENCH)},
}


def row_key(results: dict) -> str:
  """'pointmaze-giant-navigate-v0' ('visual-...' from pixels), + ' (first
  E episodes)' if cut, +
  ' (data: <file>)' when read from a --config.data_path of its own."""
  config = results["config"]
  key = config["dataset"]
  if config.get("observation") == "pixels":  # no published peer numbers
    key = "visual-" + key
  episodes = config.get("data", {}).get("max_episodes", 0)
  if episodes:
    key += f" (first {episodes} episodes)"
  coverage = config.get("graph", {}).get("coverage", DEFAULT_COVERAGE)
  if coverage != DEFAULT_COVERAGE:
    key += f" (cover {coverage:g})"
  if config.get("data_path"):
    path = config["data_path"]
    key += (f" (data: {os.path.basename(os.path.dirname(path))}/"
            f"{os.path.basename(path)})")
  return key


def collect(workdirs: list[str]) -> dict[str, list[dict]]:
  """row key -> results.json of each finished workdir, by seed."""
  rows = collections.defaultdict(list)
  for workdir in workdirs:
    path = os.path.join(workdir, "results.json")
    if not os.path.exists(path):
      continue
    with open(path) as f:
      results = json.load(f)
    if results.get("config", {}).get("family") != "ogbench":
      continue
    rows[row_key(results)].append(results)
  return dict(rows)


def summarise(runs: list[dict]) -> dict:
  rates = np.array([r["success_rate"] for r in runs])
  per_task = np.array([r["per_task"] for r in runs])
  return dict(
      seeds=sorted(int(r["config"]["seed"]) for r in runs),
      mean=float(rates.mean()), std=float(rates.std()),
      per_task_mean=[float(x) for x in per_task.mean(0)],
      episodes_per_task=sorted({int(r["episodes_per_task"]) for r in runs}),
      total_s_mean=float(np.mean([r["timings_s"]["total"] for r in runs])),
      peak_rss_gib_max=float(max(r.get("peak_rss_gib", float("nan"))
                                 for r in runs)),
      commits=sorted({str(r.get("commit")) for r in runs}))


def markdown(rows: dict[str, list[dict]]) -> str:
  """The table as markdown, with a sources list under it."""
  header = ["dataset", "Plan2Vec agent (ours)", *PEER_METHODS]
  lines = ["| " + " | ".join(header) + " |",
           "|" + "---|" * len(header)]
  sources = {}
  for key in sorted(rows):
    s = summarise(rows[key])
    seeds = len(s["seeds"])
    episodes = "/".join(map(str, s["episodes_per_task"]))
    ours = (f"**{100 * s['mean']:.1f} ± {100 * s['std']:.1f}** "
            f"({seeds} seed{'s' if seeds > 1 else ''} × 5 tasks × "
            f"{episodes} episodes)")
    peers = PEERS.get(key, {}) if key in PEERS else {}
    cells = []
    for method in PEER_METHODS:
      if method in peers:
        value, source = peers[method]
        mark = sources.setdefault(source, f"[{len(sources) + 1}]")
        cells.append(f"{value} {mark}")
      else:
        cells.append("–")
    lines.append("| " + " | ".join([key, ours, *cells]) + " |")
  lines.append("")
  for source, mark in sources.items():
    lines.append(f"{mark} {source}")
  lines += ["", "Every run:", "",
            ("| row | seed | graph nodes (cover) | success | per task | "
             "validation | total s | generation s | peak RSS GiB | commit |"),
            "|" + "---|" * 10]
  for key in sorted(rows):
    for r in sorted(rows[key], key=lambda r: r["config"]["seed"]):
      validation = r.get("validation", {})
      v = " ".join(f"{m} {x['success_rate']:.2f}"
                   for m, x in sorted(validation.items())) or "–"
      t = r["timings_s"]
      lines.append(
          f"| {key} | {r['config']['seed']} | {r['dataset']['nodes']} "
          f"({r['config']['graph']['coverage']:g}) | "
          f"{r['success_rate']:.2f} | "
          f"{' / '.join(f'{x:.2f}' for x in r['per_task'])} | {v} | "
          f"{t['total']:.0f} | {t.get('data_generation', 0):.0f} | "
          f"{r.get('peak_rss_gib', float('nan')):.2f} | "
          f"{str(r.get('commit'))[:7]}{'+' if r.get('dirty') else ''} |")
  return "\n".join(lines) + "\n"
