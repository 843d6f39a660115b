"""Figures of the Table 1 suite: paper Fig. 4 and Fig. 6 (left, centre, right).

Inputs are the numbers the suite wrote (results.json of the runs,
sample_efficiency.json, planning_cost.json); nothing here recomputes them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from p2v_jax.plots import canvas


def embeddings_vae_vs_plan2vec(path: str, panels: list[dict[str, Any]]
                               ) -> None:
  """Fig. 4: per domain, the VAE latent (top) and Plan2Vec's embedding
  (bottom, first two principal components), coloured by true position.

  panels: [{"domain", "pos" [N,2], "vae" [N,2+], "plan2vec" [N,D]}].
  """
  fig = canvas.new_figure(figsize=(3.2 * len(panels), 6.4))
  axes = fig.subplots(2, len(panels), squeeze=False)
  for col, p in enumerate(panels):
    colors = canvas.position_colors(p["pos"])
    for row, key in enumerate(("vae", "plan2vec")):
      emb = np.asarray(p[key], np.float64)
      xy = emb[:, :2] if emb.shape[1] == 2 else canvas.pca2(
          emb, p["pos"])[0]
      ax = axes[row, col]
      ax.scatter(xy[:, 0], xy[:, 1], c=colors, s=2, linewidths=0)
      ax.set_xticks([])
      ax.set_yticks([])
      ax.set_title(f"{p['domain']}: {'VAE latent' if key == 'vae' else 'Plan2Vec'}")
  fig.suptitle("Learned embeddings, coloured by true position "
               "(VAE top, Plan2Vec bottom)")
  canvas.save(fig, path)


def success_vs_plan_length(path: str, by_length: dict[str, list[dict]],
                           title: str) -> None:
  """Fig. 6 left: success rate against the optimal plan length (hops)."""
  fig = canvas.new_figure(figsize=(5, 3.6))
  ax = fig.subplots()
  for name, rows in by_length.items():
    mid = [np.sqrt(max(r["min_hops"], 1) * r["max_hops"]) for r in rows]
    ax.plot(mid, [r["success_rate"] for r in rows], "o-", label=name)
  ax.set_xscale("log", base=2)
  ax.set_xlabel("optimal plan length (hops on the learned graph)")
  ax.set_ylabel("success rate")
  ax.set_ylim(-0.02, 1.02)
  ax.set_title(title)
  ax.legend(fontsize=8)
  canvas.save(fig, path)


def sample_efficiency(path: str, rows: list[dict[str, Any]]) -> None:
  """Fig. 6 centre: success against the amount of experience: Plan2Vec's
  passive frames vs DQN's environment steps (mean and range over seeds)."""
  fig = canvas.new_figure(figsize=(5, 3.6))
  ax = fig.subplots()
  for method in sorted({r["method"] for r in rows}):
    sizes = sorted({r["frames"] for r in rows if r["method"] == method})
    vals = [[r["success_rate"] for r in rows
             if r["method"] == method and r["frames"] == n] for n in sizes]
    mean = [np.mean(v) for v in vals]
    ax.plot(sizes, mean, "o-", label=method)
    ax.fill_between(sizes, [min(v) for v in vals], [max(v) for v in vals],
                    alpha=0.2)
  ax.set_xscale("log")
  ax.set_xlabel("frames of experience (Plan2Vec: passive; DQN: env steps)")
  ax.set_ylabel("clean-v1 success rate")
  ax.set_ylim(-0.02, 1.02)
  ax.legend(fontsize=8)
  ax.set_title("sample efficiency, open_room state")
  canvas.save(fig, path)


def planning_cost(path: str, rows: list[dict[str, Any]]) -> None:
  """Fig. 6 right: nodes expanded and seconds per query against graph
  size (log-log), and on the largest graph A*'s expansions against its
  path length over Dijkstra's for each heuristic scale tried."""
  fig = canvas.new_figure(figsize=(13, 3.6))
  axes = fig.subplots(1, 3)
  for method in ("plan2vec_greedy", "astar_phi", "sptm_full"):
    sel = sorted((r for r in rows if r["method"] == method),
                 key=lambda r: r["nodes"])
    if not sel:
      continue
    n = [r["nodes"] for r in sel]
    axes[0].plot(n, [r["expanded_per_query"] for r in sel], "o-",
                 label=method)
    axes[1].plot(n, [r["seconds_per_query"] for r in sel], "o-",
                 label=method)
  for ax, label in zip(axes, ("nodes expanded per query",
                              "seconds per query")):
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("graph nodes")
    ax.set_ylabel(label)
    ax.legend(fontsize=8)
  axes[1].set_title("greedy: one walk per query; sptm_full: scipy Dijkstra",
                    fontsize=8)
  astar = [r for r in rows if r["method"] == "astar_phi"
           and r.get("calibration")]
  if astar:
    big = max(astar, key=lambda r: r["nodes"])
    dij = next(r for r in rows if r["method"] == "sptm_full"
               and r["nodes"] == big["nodes"])
    cal = sorted(big["calibration"], key=lambda c: c["scale"])
    ax = axes[2]
    ax.plot([c["path_cost_ratio"] for c in cal],
            [c["expanded_per_query"] for c in cal], "o-",
            label="A*, heuristic scale grid")
    ax.plot([1.0], [dij["expanded_per_query"]], "s", label="sptm_full (Dijkstra)")
    ax.axvline(1.0 + big["path_tolerance"], color="0.6", ls="--", lw=1,
               label=f"tolerance {big['path_tolerance']:.0%}")
    ax.set_yscale("log")
    ax.set_xlabel("path cost / Dijkstra's (calibration queries)")
    ax.set_ylabel("nodes expanded per query")
    ax.set_title(f"{big['nodes']} nodes, {big.get('edge_cost', '')} edge "
                 "costs", fontsize=8)
    ax.legend(fontsize=8)
  canvas.save(fig, path)
