"""The beyond table as one picture: every (head, objective, planner) against
today's Plan2Vec on every hard column (p2v_jax/paper/beyond.py's `gains`).

Where an idea helps in one column and hurts in another, the row shows it
as blue beside red; a framed cell clears the default switch's bar there.
"""

from __future__ import annotations

import numpy as np
from matplotlib.colors import Normalize
from matplotlib.patches import Rectangle

from p2v_jax.plots import canvas

_CLIP_POINTS = 30.0  # colour saturates here; the cell's text has the value


def plot_beyond(path: str, columns: list[str], today: dict[str, float],
                cells: dict[tuple[str, str, str], dict[str, dict]],
                bar: str) -> str:
  """Writes a heat map of gains to `path` (PNG) and returns the path.

  Args:
    path: destination PNG.
    columns: the C columns, in table order.
    today: column -> today's feasible-only success.
    cells: (head, objective, planner) -> {column: {"gain": points of
      feasible-only success over today's row, "ratio": wall time over
      today's, "qualifies": it clears the switch bar (the cell is framed)}};
      a column a combination was not measured on is left out.
    bar: the switch bar in words, for the title.
  """
  combos = sorted(cells, key=lambda c: (
      -float(np.mean([v["gain"] for v in cells[c].values()])), c))
  gain = np.full((len(combos), len(columns)), np.nan)
  for i, combo in enumerate(combos):
    for j, column in enumerate(columns):
      if column in cells[combo]:
        gain[i, j] = cells[combo][column]["gain"]
  fig = canvas.new_figure(figsize=(2.6 + 1.45 * len(columns),
                                   1.4 + 0.34 * max(len(combos), 1)))
  ax = fig.subplots()
  ax.set_facecolor("0.9")  # not measured
  image = ax.imshow(np.ma.masked_invalid(gain), cmap="RdBu", aspect="auto",
                    norm=Normalize(-_CLIP_POINTS, _CLIP_POINTS))
  for i, combo in enumerate(combos):
    for j, column in enumerate(columns):
      cell = cells[combo].get(column)
      if cell is None:
        ax.text(j, i, "–", ha="center", va="center", fontsize=7,
                color="0.5")
        continue
      strong = abs(cell["gain"]) > 0.6 * _CLIP_POINTS
      ax.text(j, i, f"{cell['gain']:+.1f}  ({cell['ratio']:.2f}×)",
              ha="center", va="center", fontsize=6.5,
              color="white" if strong else "black")
      if cell["qualifies"]:
        ax.add_patch(Rectangle((j - 0.48, i - 0.45), 0.96, 0.9, fill=False,
                               edgecolor="black", linewidth=1.4))
  ax.set_xticks(range(len(columns)),
                [f"{c}\ntoday {today[c]:.3f}" for c in columns], fontsize=7)
  ax.set_yticks(range(len(combos)), [", ".join(c) for c in combos],
                fontsize=7)
  ax.xaxis.tick_top()
  ax.set_title(
      "feasible-only success over today's l2, value_iteration, greedy "
      "(points; wall-time ratio)\n"
      f"framed: {bar}; grey: not measured", fontsize=8)
  bar = fig.colorbar(image, ax=ax, shrink=min(0.8, max(0.45, 4.0 / max(len(combos), 1))))
  bar.set_label("gain (points)", fontsize=7)
  return canvas.save(fig, path)
