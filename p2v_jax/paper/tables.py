"""Table 1: per-cell results gathered into the stable `table1.json` rows.

A cell is (domain, obs, method); its value is the mean ± std over seeds of
`clean-v1` success rates in [0, 1]. Plan2Vec and every baseline come from
the same run's results.json (same graph, same test pairs); DQN rows come
from its own runs. `paper` is the paper's Table 1 entry as a fraction
(None where the paper has none). The paper's numbers were measured under a
protocol that leaked ground truth (see clean-v1 in BUILD.md); they are
context, not a bar.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from p2v_jax import files

DOMAINS = ("open_room", "table", "c_maze")
# Paper Table 1 (percent). State: "Euclidean" is our oracle, "Plan2vec (L2)"
# is Plan2Vec. Image: Plan2vec (L2), SPTM (1-step), VAE, Random.
_PAPER_PERCENT = {
    ("state", "oracle"): (100.0, 96.3, 88.7),
    ("state", "plan2vec"): (100.0, 96.6, 86.0),
    ("image", "plan2vec"): (90.0, 76.4, 80.2),
    ("image", "sptm_1step"): (39.7, 23.7, 31.4),
    ("image", "vae"): (73.9, 30.2, 52.7),
    ("image", "random"): (3.2, 3.5, 4.7),
}
PAPER = {(d, obs, m): v / 100.0 for (obs, m), vals in _PAPER_PERCENT.items()
         for d, v in zip(DOMAINS, vals)}

# Methods that read ground truth (context only; no 0.5 margin asked).
USES_GROUND_TRUTH = ("oracle",)
# baselines that also act in the simulator (more than the passive data)
ACTS_IN_SIMULATOR = ("dqn",)
# Plan2Vec's own success measured stricter: walks whose every hop is
# feasible by ground truth, and closed-loop-v1 (the agent in the simulator)
PLAN2VEC_CHECKED = {"plan2vec_feasible": "feasible_success_rate",
                    "plan2vec_closed_loop": "closed_loop"}
METHOD_ORDER = ("plan2vec", *PLAN2VEC_CHECKED, "sptm_1step", "sptm_full",
                "vae", "random", "dqn", "oracle")


def cell_values(results: Iterable[dict[str, Any]]
                ) -> dict[tuple[str, str, str], dict[int, float]]:
  """{(domain, obs, method): {seed: success}} from results.json dicts."""
  cells: dict[tuple[str, str, str], dict[int, float]] = {}
  for r in results:
    key = (r["domain"], r["obs"])
    cells.setdefault((*key, "plan2vec"), {})[r["seed"]] = r["success_rate"]
    for name, field in PLAN2VEC_CHECKED.items():
      value = r.get(field)
      if isinstance(value, dict):  # closed_loop: {"success_rate", ...}
        value = value.get("success_rate")
      if value is not None:
        cells.setdefault((*key, name), {})[r["seed"]] = value
    for name, value in r.get("baselines", {}).items():
      if name == "dijkstra":  # older runs: the same number as sptm_full
        name = "sptm_full"
      cells.setdefault((*key, name), {})[r["seed"]] = value
  return cells


def rows(cells: dict[tuple[str, str, str], dict[int, float]]
         ) -> list[dict[str, Any]]:
  """The stable table1.json rows, in domain / obs / method order."""

  def order(key):
    d, obs, m = key
    return (DOMAINS.index(d) if d in DOMAINS else len(DOMAINS), d,
            obs != "state", METHOD_ORDER.index(m)
            if m in METHOD_ORDER else len(METHOD_ORDER), m)

  out = []
  for key in sorted(cells, key=order):
    seeds = sorted(cells[key])
    values = np.array([cells[key][s] for s in seeds], float)
    out.append({"domain": key[0], "obs": key[1], "method": key[2],
                "seeds": seeds, "mean": float(values.mean()),
                "std": float(values.std()), "paper": PAPER.get(key)})
  return out


def margins(table: list[dict[str, Any]]) -> list[dict[str, Any]]:
  """Per (domain, obs): Plan2Vec's mean minus the best baseline that uses
  no ground truth (sptm_full excluded: it is full search, not a 1-step
  planner), the same over the passive-data baselines only (DQN, which acts
  in the simulator, left out), and the order of plan2vec / vae /
  sptm_1step / random."""
  by = {}
  for r in table:
    by.setdefault((r["domain"], r["obs"]), {})[r["method"]] = r["mean"]
  out = []
  for (d, obs), m in by.items():
    if "plan2vec" not in m:
      continue
    rivals = {k: v for k, v in m.items()
              if k not in ("plan2vec", "sptm_full", *PLAN2VEC_CHECKED,
                           *USES_GROUND_TRUTH)}
    passive = {k: v for k, v in rivals.items()
               if k not in ACTS_IN_SIMULATOR}
    best = max(rivals, key=rivals.get) if rivals else None
    best_passive = max(passive, key=passive.get) if passive else None
    paper_order = [k for k in ("plan2vec", "vae", "sptm_1step", "random")
                   if k in m]
    found = sorted(paper_order, key=lambda k: -m[k])
    out.append({"domain": d, "obs": obs, "plan2vec": m["plan2vec"],
                "best_baseline": best,
                "margin": None if best is None else m["plan2vec"] - rivals[
                    best],
                "best_passive_baseline": best_passive,
                "margin_passive": None if best_passive is None else
                                  m["plan2vec"] - passive[best_passive],
                "paper_order": paper_order, "found_order": found,
                "order_agrees": found == paper_order})
  return out


def markdown(table: list[dict[str, Any]],
             margin_rows: list[dict[str, Any]]) -> str:
  """table1.md: one row per (domain, obs), one column per method."""
  methods = [m for m in METHOD_ORDER if any(r["method"] == m for r in table)]
  by = {(r["domain"], r["obs"], r["method"]): r for r in table}
  keys = sorted({(r["domain"], r["obs"]) for r in table},
                key=lambda k: (k[1] != "state", DOMAINS.index(k[0])
                               if k[0] in DOMAINS else 9))
  lines = ["| domain | obs | " + " | ".join(methods) + " |",
           "|---|---|" + "---|" * len(methods)]
  for d, obs in keys:
    cells = []
    for m in methods:
      r = by.get((d, obs, m))
      if r is None:
        cells.append("—")
        continue
      text = f"{r['mean']:.3f} ± {r['std']:.3f}"
      if r["paper"] is not None:
        text += f" (paper {r['paper']:.3f})"
      cells.append(text)
    lines.append(f"| {d} | {obs} | " + " | ".join(cells) + " |")
  lines += ["", "Seeds per cell: " + ", ".join(sorted(
      {str(r["seeds"]) for r in table})) + ". `oracle` is greedy on the true "
      "distance (ground truth; context only). `sptm_full` is Dijkstra on the "
      "learned graph. `plan2vec_feasible` counts only Plan2Vec's walks whose "
      "every hop is feasible by ground truth; `plan2vec_closed_loop` is "
      "closed-loop-v1 (the agent executing its plans in the simulator, "
      "unseen starts and goals). Paper numbers come from a protocol that "
      "leaked ground truth.", "", ("| domain | obs | margin over best baseline (no GT) | "
      "best baseline | margin over passive-data baselines | best of those "
      "| paper order plan2vec > vae > sptm_1step > random "
      "| found order |"), "|---|---|---|---|---|---|---|---|"]
  signed = lambda v: "—" if v is None else f"{v:+.3f}"
  for r in margin_rows:
    lines.append(f"| {r['domain']} | {r['obs']} | {signed(r['margin'])} | "
                 f"{r['best_baseline']} | "
                 f"{signed(r.get('margin_passive'))} | "
                 f"{r.get('best_passive_baseline')} | "
                 f"{'agrees' if r['order_agrees'] else 'differs'} | "
                 f"{' > '.join(r['found_order'])} |")
  return "\n".join(lines) + "\n"


def dump(path: str, obj: Any) -> None:
  """JSON, written atomically."""
  files.write_json(path, obj)
