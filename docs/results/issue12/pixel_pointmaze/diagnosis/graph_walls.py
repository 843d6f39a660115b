"""A workdir's graph against the medium maze map (ground truth, for the
report only): edges whose segment (21 samples) enters a wall cell, and
edges between the cells of the route task 3 must take.

  python graph_walls.py WORKDIR FILE.npz [--nodes-every-10th]

FILE holds qpos for the run's node set (the pixel frame file), or, with
--nodes-every-10th, for every frame (a state file with node_stride 10).
"""
import itertools
import json
import sys
from collections import Counter

import numpy as np

MEDIUM = np.array([[1, 1, 1, 1, 1, 1, 1, 1], [1, 0, 0, 1, 1, 0, 0, 1],
                   [1, 0, 0, 1, 0, 0, 0, 1], [1, 1, 0, 0, 0, 1, 1, 1],
                   [1, 0, 0, 1, 0, 0, 0, 1], [1, 0, 1, 0, 0, 1, 0, 1],
                   [1, 0, 0, 0, 1, 0, 0, 1], [1, 1, 1, 1, 1, 1, 1, 1]])
ROUTE = [(5, 3), (6, 3), (6, 2), (6, 1), (5, 1), (4, 1), (4, 2)]


def cell(xy):
  return (np.floor((xy[..., 1] + 4) / 4 + 0.5).astype(int),
          np.floor((xy[..., 0] + 4) / 4 + 0.5).astype(int))


def main(workdir, path, every_10th):
  g = np.load(workdir + "/graph.npz")
  keep = np.load(workdir + "/graph_nodes.npy")
  with np.load(path) as f:
    q, term = f["qpos"], f["terminals"]
  if every_10th:
    ep = np.concatenate([[0], np.cumsum(term[:-1])])
    starts = np.concatenate([[0], np.nonzero(term[:-1])[0] + 1])
    q = q[(np.arange(len(q)) - starts[ep]) % 10 == 0]
  pos = q[keep]
  idx, valid = g["idx"], g["valid"]
  src = np.broadcast_to(np.arange(len(pos))[:, None], idx.shape)[valid]
  dst = idx[valid]
  t = np.linspace(0, 1, 21)[:, None, None]
  pts = pos[src][None] * (1 - t) + pos[dst][None] * t
  i, j = cell(pts)
  through = (MEDIUM[np.clip(i, 0, 7), np.clip(j, 0, 7)] == 1).any(0)
  ci, cj = cell(pos)
  pairs = Counter(zip(ci[src], cj[src], ci[dst], cj[dst]))
  route = {f"{a}->{b}": pairs[a + b] for a, b in itertools.pairwise(ROUTE)}
  print(json.dumps(dict(workdir=workdir, nodes=len(pos), edges=len(dst),
                        edges_through_walls=int(through.sum()),
                        mean_edge_length=float(np.linalg.norm(
                            pos[src] - pos[dst], axis=1).mean()),
                        route_edges=route), indent=2))


if __name__ == "__main__":
  main(sys.argv[1], sys.argv[2], "--nodes-every-10th" in sys.argv[3:])
