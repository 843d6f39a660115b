"""The state local metric's all-pairs scoring in PyTorch: the speed peer.

The same network with the same weights (`StatePairMetric`: normalise ->
embed -> split first layer, so each point's query and key halves are
computed once -> the head MLP on relu(query + key) for every pair), scored
the way `neighbors.search_neighbors` scores it: query chunks of C rows
against every key in blocks, then the K lowest scores of each row. PyTorch
runs eagerly on CPU (`torch.inference_mode`), at every thread count asked
for and every key block; the best is its number. Only the benchmark uses
this module, and only when torch is installed (the `torch-peer` extra).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from p2v_jax import local_metric as lm


def available() -> bool:
  try:
    import torch  # pylint: disable=import-outside-toplevel,unused-import  # noqa: F401
  except ImportError:
    return False
  return True


def state_weights(metric: lm.LocalMetric, params) -> dict[str, Any]:
  """The StatePairMetric's weights as numpy: normaliser, embed, halves,
  head layers [(kernel [in, out], bias [out]), ...]."""
  net = metric.net.bind(params)
  get = lambda v: np.asarray(v[...], np.float32)
  return dict(
      mean=get(net.normalize.mean), inv_std=get(net.normalize.inv_std),
      embed=(get(net.embed.kernel), get(net.embed.bias)),
      first_query=(get(net.first_query.kernel), get(net.first_query.bias)),
      first_key=get(net.first_key.kernel),
      head=[(get(layer.kernel), get(layer.bias))
            for layer in net.head.layers])


class TorchStateMetric:
  """The network in PyTorch (weights from `state_weights`)."""

  def __init__(self, weights: dict[str, Any]):
    import torch  # pylint: disable=import-outside-toplevel
    self.torch = torch
    t = lambda a: torch.from_numpy(np.array(a, np.float32))  # a writable copy
    self.mean, self.inv_std = t(weights["mean"]), t(weights["inv_std"])
    self.embed = tuple(map(t, weights["embed"]))
    self.first_query = tuple(map(t, weights["first_query"]))
    self.first_key = t(weights["first_key"])
    self.head = [(t(k), t(b)) for k, b in weights["head"]]

  def encode(self, obs):
    """[N, D] -> (query half [N, H], key half [N, H])."""
    e = self.torch.relu(((obs - self.mean) * self.inv_std) @ self.embed[0]
                        + self.embed[1])
    return e @ self.first_query[0] + self.first_query[1], e @ self.first_key

  def combine(self, query, key):
    """[C, 1, H] + [1, B, H] -> [C, B] scores."""
    x = self.torch.relu(query + key)
    for kernel, bias in self.head[:-1]:
      x = self.torch.relu(self.torch.addmm(bias, x.reshape(-1, x.shape[-1]),
                                           kernel).reshape(*x.shape[:-1], -1))
    kernel, bias = self.head[-1]
    return (x @ kernel + bias)[..., 0]

  def nearest(self, obs: np.ndarray, num_neighbors: int, chunk_size: int,
              key_block: int) -> tuple[np.ndarray, np.ndarray]:
    """(idx int64 [N, K], scores float32 [N, K]): each point's K lowest
    scores against all points, itself included."""
    torch = self.torch
    with torch.inference_mode():
      x = torch.from_numpy(np.array(obs, np.float32))
      query, key = self.encode(x)
      n = len(x)
      idx = np.empty((n, num_neighbors), np.int64)
      scores = np.empty((n, num_neighbors), np.float32)
      for lo in range(0, n, chunk_size):
        q = query[lo:lo + chunk_size, None, :]
        row = torch.cat([self.combine(q, key[None, b:b + key_block])
                         for b in range(0, n, key_block)], dim=1)
        best = torch.topk(row, num_neighbors, dim=1, largest=False)
        idx[lo:lo + chunk_size] = best.indices.numpy()
        scores[lo:lo + chunk_size] = best.values.numpy()
    return idx, scores


def bench(metric: lm.LocalMetric, params, obs: np.ndarray,
          num_neighbors: int, threads: tuple[int, ...] = (1, 2),
          key_blocks: tuple[int, ...] = (256, 1024, 4096),
          chunk_size: int = 128, check_pairs: int = 2000,
          seed: int = 0) -> dict[str, Any]:
  """Times `TorchStateMetric.nearest` over every (threads, key_block).

  Returns:
    {"torch_pairs_per_s" (the best), "torch_best": {threads, key_block,
     seconds}, "torch_trials": [...], "torch_version",
     "torch_max_score_difference" (against the JAX metric on
     `check_pairs` random pairs: the same network)}.
  """
  import torch  # pylint: disable=import-outside-toplevel
  peer = TorchStateMetric(state_weights(metric, params))
  rng = np.random.default_rng(seed)
  a, b = rng.integers(0, len(obs), (2, check_pairs))
  with torch.inference_mode():
    qa, _ = peer.encode(torch.from_numpy(obs[a]))
    _, kb = peer.encode(torch.from_numpy(obs[b]))
    ours = peer.combine(qa[:, None], kb[:, None])[:, 0].numpy()
  theirs = np.asarray(metric.scores(params, obs[a], obs[b]))
  before = torch.get_num_threads()
  trials = []
  try:
    for count in threads:
      torch.set_num_threads(count)
      for block in key_blocks:
        peer.nearest(obs[:chunk_size], num_neighbors, chunk_size, block)
        start = time.perf_counter()
        peer.nearest(obs, num_neighbors, chunk_size, block)
        trials.append(dict(threads=count, key_block=block,
                           seconds=time.perf_counter() - start))
  finally:
    torch.set_num_threads(before)
  best = min(trials, key=lambda t: t["seconds"])
  n = len(obs)
  return dict(torch_pairs_per_s=n * n / best["seconds"], torch_best=best,
              torch_trials=trials, torch_version=torch.__version__,
              torch_max_score_difference=float(np.max(np.abs(ours - theirs))))
