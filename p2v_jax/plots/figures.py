"""Figures for Plan2Vec experiments (paper Figs. 3a, 3c, 4, 5, 8 and 9).

Each `plot_*` writes one PNG atomically; inputs are numpy arrays, positions
`pos` [N, 2] are ground truth for plotting only (see plots/canvas.py for the
arena, walls and canvas conventions). No JAX, no pyplot.
"""

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.lines import Line2D

from p2v_jax.plots import canvas

_HEXBIN_MIN_POINTS = 20000  # unlabelled metric plots switch to hexbin here
_MAX_SCATTER_POINTS = 50000  # labelled metric plots subsample above this
_LABEL_NAMES = {0: 'same (0)', 1: 'near (1)', 2: 'far (2)'}
_LABEL_COLORS = {0: 'tab:green', 1: 'tab:red', 2: 'tab:blue'}
_TRAJ_COLOR = 'tab:blue'
_CROSS_COLOR = 'tab:red'




# --------------------------------------------------------------------------
# Figures.
# --------------------------------------------------------------------------


def plot_local_metric_vs_distance(path, true_distance, score, threshold=None,
                                  labels=None):
  """Paper Fig. 3a: learned local-metric score against true distance.

  Each point is one pair of observations. Without labels, pairs are drawn as
  a faint scatter (or a hexbin density when there are many pairs); with
  labels, pairs are coloured by their training label. A binned median curve
  of the score is overlaid, and the neighbour threshold, if given, as a
  horizontal dashed line.

  Args:
    path: Output PNG path.
    true_distance: float [M], ground-truth L2 distance between the pair.
    score: float [M], local-metric score of the pair (0 same .. 2 far).
    threshold: Optional float, neighbour radius on the score axis.
    labels: Optional int [M], 0 same / 1 near / 2 far.

  Returns:
    The path written, as a str.
  """
  d = np.asarray(true_distance, dtype=np.float64).reshape(-1)
  s = np.asarray(score, dtype=np.float64).reshape(-1)
  if d.shape != s.shape:
    raise ValueError(f'true_distance {d.shape} and score {s.shape} differ')
  lab = None
  if labels is not None:
    lab = np.asarray(labels).reshape(-1).astype(np.int64)
    if lab.shape != d.shape:
      raise ValueError(f'labels {lab.shape} and score {s.shape} differ')
  ok = np.isfinite(d) & np.isfinite(s)
  d, s = d[ok], s[ok]
  if lab is not None:
    lab = lab[ok]
  m = d.size

  fig = canvas.new_figure()
  ax = fig.add_subplot()
  if lab is not None:
    idx = np.arange(m)
    if m > _MAX_SCATTER_POINTS:
      rng = np.random.default_rng(0)
      idx = np.sort(rng.choice(m, _MAX_SCATTER_POINTS, replace=False))
    for value in np.unique(lab):
      sel = idx[lab[idx] == value]
      name = _LABEL_NAMES.get(int(value), f'label {int(value)}')
      ax.scatter(d[sel], s[sel], s=4, alpha=0.35, linewidths=0,
                 color=_LABEL_COLORS.get(int(value), 'tab:gray'),
                 label=f'{name}, n={int(np.sum(lab == value))}',
                 rasterized=True)
  elif m >= _HEXBIN_MIN_POINTS:
    hb = ax.hexbin(d, s, gridsize=60, bins='log', cmap='Blues', mincnt=1)
    fig.colorbar(hb, ax=ax, label='pairs per cell (log)')
  else:
    ax.scatter(d, s, s=4, alpha=0.3, linewidths=0, color='tab:blue',
               label=f'pairs, n={m}', rasterized=True)

  centers, medians = canvas.binned_median(d, s)
  if centers.size:
    ax.plot(centers, medians, color='black', linewidth=2,
            label='binned median score')
  if threshold is not None:
    ax.axhline(float(threshold), color='tab:orange', linestyle='--',
               linewidth=1.5, label=f'neighbour threshold = {threshold:.3g}')
  ax.set_xlabel('true L2 distance between observations')
  ax.set_ylabel('learned local-metric score')
  ax.set_title(f'Local metric vs. true distance ({m} pairs)')
  ax.grid(True, alpha=0.3)
  if ax.get_legend_handles_labels()[0]:
    legend = ax.legend(loc='lower right', fontsize=8, markerscale=3)
    for handle in legend.legend_handles:
      handle.set_alpha(1.0)
  return canvas.save(fig, path)


def plot_graph(path, pos, src, dst, cross_trajectory, walls=None,
               max_edges=20000, seed=0):
  """Paper Fig. 3c: the neighbour graph on the arena.

  Nodes are tiny dots; trajectory edges (from the dataset) and
  cross-trajectory edges (shortcuts found by the local metric) are drawn in
  different colours, with their counts in the legend. When there are more
  than `max_edges` edges a deterministic random subset is drawn and the
  title says so; the legend still counts all edges.

  Args:
    path: Output PNG path.
    pos: float [N, 2], node positions.
    src: int [E], edge source node indices.
    dst: int [E], edge destination node indices.
    cross_trajectory: bool [E], True for edges joining different
      trajectories (learned shortcuts).
    walls: Optional float [W, 2, 2] of (center_xy, half_size_xy) rows.
    max_edges: Most edges to draw.
    seed: Seed of the subset drawn when E > max_edges.

  Returns:
    The path written, as a str.
  """
  pos = canvas.as_pos(pos)
  src = np.asarray(src).reshape(-1).astype(np.int64)
  dst = np.asarray(dst).reshape(-1).astype(np.int64)
  cross = np.asarray(cross_trajectory).reshape(-1).astype(bool)
  if not src.shape == dst.shape == cross.shape:
    raise ValueError(f'src {src.shape}, dst {dst.shape} and '
                     f'cross_trajectory {cross.shape} must match')
  n_edges = src.size
  n_cross = int(cross.sum())
  n_traj = n_edges - n_cross

  idx = np.arange(n_edges)
  subsampled = n_edges > max_edges
  if subsampled:
    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(n_edges, max(int(max_edges), 0), replace=False))

  fig = canvas.new_figure()
  ax = fig.add_subplot()
  canvas.draw_arena(ax, walls)
  ax.scatter(pos[:, 0], pos[:, 1], s=1.5, color='0.2', linewidths=0,
             zorder=2, rasterized=True)
  segments = np.stack([pos[src[idx]], pos[dst[idx]]], axis=1)  # [e, 2, 2]
  sel_cross = cross[idx]
  ax.add_collection(LineCollection(segments[~sel_cross], colors=_TRAJ_COLOR,
                                   linewidths=0.5, alpha=0.5, zorder=3))
  ax.add_collection(LineCollection(segments[sel_cross], colors=_CROSS_COLOR,
                                   linewidths=0.6, alpha=0.6, zorder=4))
  handles = [
      Line2D([], [], color=_TRAJ_COLOR, label=f'trajectory edges: {n_traj}'),
      Line2D([], [], color=_CROSS_COLOR,
             label=f'cross-trajectory edges: {n_cross}'),
      Line2D([], [], color='0.2', marker='.', linestyle='none',
             label=f'nodes: {pos.shape[0]}'),
  ]
  fig.legend(handles=handles, loc='outside lower center', ncol=3, fontsize=8)
  title = f'Neighbour graph: {pos.shape[0]} nodes, {n_edges} edges'
  if subsampled:
    title += f'\n(showing a random {idx.size} of {n_edges} edges)'
  ax.set_title(title)
  return canvas.save(fig, path)


def plot_value_map(path, pos, value, goal_pos, walls=None, title=None):
  """Paper Fig. 5: learned cost-to-go to one goal over the dataset.

  Nodes are coloured by their cost-to-go (red near the goal, blue far, as
  in the paper); non-finite values (e.g. unreachable nodes) are drawn as
  small grey crosses. The goal is a star.

  Args:
    path: Output PNG path.
    pos: float [N, 2], node positions.
    value: float [N], cost-to-go of each node to the goal.
    goal_pos: float [2], goal position.
    walls: Optional float [W, 2, 2] of (center_xy, half_size_xy) rows.
    title: Optional figure title.

  Returns:
    The path written, as a str.
  """
  pos = canvas.as_pos(pos)
  value = np.asarray(value, dtype=np.float64).reshape(-1)
  if value.shape[0] != pos.shape[0]:
    raise ValueError(f'value {value.shape} does not match pos {pos.shape}')
  goal = np.asarray(goal_pos, dtype=np.float64).reshape(-1)
  if goal.shape != (2,):
    raise ValueError(f'goal_pos must have shape [2], got {goal.shape}')

  fig = canvas.new_figure()
  ax = fig.add_subplot()
  canvas.draw_arena(ax, walls)
  ok = np.isfinite(value)
  if np.any(~ok):
    ax.scatter(pos[~ok, 0], pos[~ok, 1], s=6, marker='x', color='0.6',
               linewidths=0.5, zorder=2,
               label=f'no finite value: {int(np.sum(~ok))}')
  if np.any(ok):
    sc = ax.scatter(pos[ok, 0], pos[ok, 1], c=value[ok], cmap='coolwarm_r',
                    s=6, linewidths=0, zorder=3, rasterized=True)
    fig.colorbar(sc, ax=ax, shrink=0.8,
                 label='learned cost-to-go (low = close to goal)')
  ax.scatter([goal[0]], [goal[1]], marker='*', s=260, color='gold',
             edgecolors='black', linewidths=1.0, zorder=5, label='goal')
  fig.legend(*ax.get_legend_handles_labels(), loc='outside lower center',
             ncol=2, fontsize=8)
  ax.set_title(title if title is not None else 'Learned cost-to-go to goal')
  return canvas.save(fig, path)


def plot_embedding(path, embedding, pos, walls=None):
  """Paper Fig. 4: does the embedding preserve the arena layout?

  Left panel: dataset positions coloured by a 2-D colour map of position.
  Right panel: the embedding projected on its first two principal
  components (numpy SVD), in the same colours. For d == 1 the embedding is
  plotted against zeros.

  Args:
    path: Output PNG path.
    embedding: float [N, d], d >= 1, embedding of each observation.
    pos: float [N, 2], ground-truth position of each observation.
    walls: Optional float [W, 2, 2] of (center_xy, half_size_xy) rows.

  Returns:
    The path written, as a str.
  """
  pos = canvas.as_pos(pos)
  emb = np.asarray(embedding, dtype=np.float64)
  if emb.ndim == 1:
    emb = emb[:, None]
  if emb.ndim != 2 or emb.shape[0] != pos.shape[0] or emb.shape[1] < 1:
    raise ValueError(f'embedding must have shape [N, d] with N = '
                     f'{pos.shape[0]}, got {emb.shape}')
  colors = canvas.position_colors(pos)
  proj, explained = canvas.pca2(emb, pos)

  fig = canvas.new_figure(figsize=(10.0, 5.0))
  ax_pos, ax_emb = fig.subplots(1, 2)
  canvas.draw_arena(ax_pos, walls)
  ax_pos.scatter(pos[:, 0], pos[:, 1], c=colors, s=6, linewidths=0,
                 zorder=2, rasterized=True)
  ax_pos.set_title('Dataset positions (colour = position)')

  ax_emb.scatter(proj[:, 0], proj[:, 1], c=colors, s=6, linewidths=0,
                 rasterized=True)
  d = emb.shape[1]
  if d == 1:
    ax_emb.set_title('Embedding (d = 1) vs. zeros, same colours')
    ax_emb.set_xlabel('embedding value (centred)')
    ax_emb.set_ylabel('0')
  else:
    ax_emb.set_aspect('equal', adjustable='datalim')
    ax_emb.set_title(f'Embedding (d = {d}): first 2 principal components')
    ax_emb.set_xlabel(f'PC 1 ({100 * explained[0]:.0f}% of variance)')
    ax_emb.set_ylabel(f'PC 2 ({100 * explained[1]:.0f}% of variance)')
  ax_emb.grid(True, alpha=0.3)
  return canvas.save(fig, path)


def plot_plans(path, pos, paths, goals, successes, walls=None):
  """Greedy plans drawn on the arena.

  Each plan is a polyline through the positions of its nodes, green if it
  reached its goal and red otherwise; its start is a circle and its goal a
  star of the same colour.

  Args:
    path: Output PNG path.
    pos: float [N, 2], node positions.
    paths: list of P int arrays [L_p], node indices visited by each plan.
    goals: int [P], goal node index of each plan.
    successes: bool [P], whether each plan reached its goal.
    walls: Optional float [W, 2, 2] of (center_xy, half_size_xy) rows.

  Returns:
    The path written, as a str.
  """
  pos = canvas.as_pos(pos)
  goals = np.asarray(goals).reshape(-1).astype(np.int64)
  successes = np.asarray(successes).reshape(-1).astype(bool)
  n_plans = len(paths)
  if goals.shape[0] != n_plans or successes.shape[0] != n_plans:
    raise ValueError(f'{n_plans} paths but goals {goals.shape} and '
                     f'successes {successes.shape}')

  fig = canvas.new_figure()
  ax = fig.add_subplot()
  canvas.draw_arena(ax, walls)
  ax.scatter(pos[:, 0], pos[:, 1], s=1, color='0.8', linewidths=0, zorder=2,
             rasterized=True)
  for plan, goal, ok in zip(paths, goals, successes):
    color = 'tab:green' if ok else 'tab:red'
    nodes = np.asarray(plan).reshape(-1).astype(np.int64)
    if nodes.size:
      xy = pos[nodes]
      ax.plot(xy[:, 0], xy[:, 1], color=color, linewidth=1.4, alpha=0.85,
              zorder=3)
      ax.scatter([xy[0, 0]], [xy[0, 1]], marker='o', s=30, color=color,
                 edgecolors='black', linewidths=0.6, zorder=4)
    ax.scatter([pos[goal, 0]], [pos[goal, 1]], marker='*', s=160,
               color=color, edgecolors='black', linewidths=0.6, zorder=5)
  n_ok = int(successes.sum())
  handles = [
      Line2D([], [], color='tab:green', label=f'reached goal: {n_ok}'),
      Line2D([], [], color='tab:red',
             label=f'failed: {n_plans - n_ok}'),
      Line2D([], [], color='0.3', marker='o', linestyle='none',
             markeredgecolor='black', label='start'),
      Line2D([], [], color='0.3', marker='*', linestyle='none', markersize=11,
             markeredgecolor='black', label='goal'),
  ]
  fig.legend(handles=handles, loc='outside lower center', ncol=4, fontsize=8)
  ax.set_title(f'Greedy plans: {n_ok} of {n_plans} reached the goal')
  return canvas.save(fig, path)


def plot_frame_neighbors(path, obs, queries, neighbors, scores, labels=None):
  """Sample frames (left column) beside their graph neighbours.

  Args:
    path: output PNG.
    obs: uint8 [N, H, W] frames.
    queries: int [S] query frame indices.
    neighbors: int [S, K] neighbour indices per query (-1 = none).
    scores: float [S, K] local-metric score of each neighbour.
    labels: optional list of S strings (e.g. 'traj 3 / t 4').
  """
  queries = np.asarray(queries)
  neighbors = np.asarray(neighbors)
  s, k = neighbors.shape
  fig = canvas.new_figure(figsize=(1.3 * (k + 1), 1.45 * s))
  for r in range(s):
    for c in range(k + 1):
      ax = fig.add_subplot(s, k + 1, r * (k + 1) + c + 1)
      ax.set_xticks([])
      ax.set_yticks([])
      idx = queries[r] if c == 0 else neighbors[r, c - 1]
      if idx < 0:
        ax.axis('off')
        continue
      ax.imshow(obs[idx], cmap='gray', vmin=0, vmax=255)
      if c == 0:
        ax.set_title(labels[r] if labels else f'frame {idx}', fontsize=7)
        for spine in ax.spines.values():
          spine.set_edgecolor('tab:red')
          spine.set_linewidth(2)
      else:
        ax.set_title(f'f={scores[r, c - 1]:.2f}', fontsize=7)
  fig.suptitle('sample frames (red) and their graph neighbours, '
               'local-metric score above each', fontsize=9)
  return canvas.save(fig, path)


def plot_vae_samples(path, frames, recons, samples):
  """VAE baseline: input frames, their reconstructions and prior samples
  (rows), uint8 [K, H, W] each."""
  rows = (("input", frames), ("reconstruction", recons), ("prior sample",
                                                          samples))
  k = max(len(frames), len(samples))
  fig = canvas.new_figure(figsize=(1.2 * k, 3.9))
  axes = fig.subplots(3, k, squeeze=False)
  for r, (label, images) in enumerate(rows):
    for c in range(k):
      ax = axes[r, c]
      ax.axis("off")
      if c < len(images):
        ax.imshow(np.asarray(images[c]).squeeze(), cmap="gray", vmin=0,
                  vmax=255)
    axes[r, 0].set_title(label, fontsize=8, loc="left")
  canvas.save(fig, path)


def plot_vae_convergence(path, rows, plateau_steps=None):
  """VAE baseline: held-out loss per pixel against training steps (log x),
  the plateau marked; rows as vae_convergence.sweep_steps returns them."""
  steps = [r["steps"] for r in rows]
  fig = canvas.new_figure(figsize=(4.5, 3.2))
  ax = fig.subplots()
  ax.plot(steps, [r["heldout_loss"] for r in rows], "o-", label="held-out")
  ax.set_xscale("log")
  ax.set_xticks(steps, [str(s) for s in steps])
  ax.minorticks_off()
  losses = [r["heldout_loss"] for r in rows]
  # +-2 % around the curve: a flat curve looks flat
  ax.set_ylim(min(losses) * 0.98, max(losses) * 1.02)
  if plateau_steps is not None:
    ax.axvline(plateau_steps, color="gray", ls="--",
               label=f"plateau: {plateau_steps} steps")
  ax.set_xlabel("VAE training steps")
  ax.set_ylabel("negative ELBO per pixel")
  ax.legend(fontsize=8)
  canvas.save(fig, path)


def plot_neighbor_histogram(path, same_counts, other_counts, threshold=None):
  """Paper Fig. 8: neighbours per node, from the node's own trajectory and
  from other trajectories (int [N] each)."""
  fig = canvas.new_figure(figsize=(5.5, 3.4))
  ax = fig.subplots()
  top = int(max(np.max(same_counts, initial=0),
                np.max(other_counts, initial=0))) + 2
  bins = np.arange(0, top) - 0.5 if top <= 60 else 40
  ax.hist(same_counts, bins=bins, alpha=0.6, label='same trajectory')
  ax.hist(other_counts, bins=bins, alpha=0.6, label='other trajectories')
  ax.set_xlabel('neighbours per node')
  ax.set_ylabel('nodes')
  title = 'neighbours in the learned graph'
  if threshold is not None:
    title += f' (threshold {threshold:g})'
  ax.set_title(title, fontsize=9)
  ax.legend(fontsize=8)
  canvas.save(fig, path)


def plot_plan_strip(path, frames, above, below, title=None):
  """Paper Fig. 9: the frames of a plan in a row (uint8 [K, H, W]), a label
  above each (trajectory / step) and one below (local-metric score)."""
  k = len(frames)
  fig = canvas.new_figure(figsize=(1.25 * k, 1.9))
  axes = fig.subplots(1, k, squeeze=False)[0]
  for ax, frame, top, bottom in zip(axes, frames, above, below):
    ax.imshow(np.asarray(frame).squeeze(), cmap='gray', vmin=0, vmax=255)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(top, fontsize=6)
    ax.set_xlabel(bottom, fontsize=7)
  if title:
    fig.suptitle(title, fontsize=9)
  canvas.save(fig, path)
