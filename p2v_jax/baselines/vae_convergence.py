"""How long the VAE baseline must train: held-out loss against steps.

Each point is a VAE trained from scratch for S steps exactly as the
pipeline trains its baseline (`vae.train_vae` with its defaults: the KL
warm-up a third of S), so the point at S is the baseline a run with
`eval.vae_steps = S` gets. The loss is the held-out negative ELBO per
pixel (reconstruction + KL, on the frames `train_vae` keeps out).
"""

from __future__ import annotations

import json
import os
from typing import Any
from collections.abc import Callable

import numpy as np

from p2v_jax import files
from p2v_jax.baselines import vae


def heldout_loss(metrics: dict[str, float], pixels: int) -> float:
  """Negative held-out ELBO per pixel from `train_vae`'s metrics."""
  return -metrics["elbo"] / pixels


def sweep_steps(obs: np.ndarray, steps: list[int], *, latent: int,
                seed: int, path: str | None = None,
                log: Callable[[str], None] = print) -> list[dict[str, Any]]:
  """Trains one VAE per step count; rows sorted by steps.

  Resumable: with `path`, rows already in that JSON file (same latent and
  seed) are kept and each new row is written (atomically) as it finishes.

  Args:
    obs: uint8 [N, H, W] frames.
    steps: step counts S, each > 0.
    latent, seed: as `vae.train_vae`.

  Returns:
    [{"steps", "heldout_loss", "recon_loss", "kl", "train_seconds"}].
  """
  if not steps or min(steps) <= 0:
    raise ValueError(f"steps must be positive, got {steps}")
  pixels = int(np.prod(obs.shape[1:]))
  rows = {}
  if path and os.path.exists(path):
    with open(path) as f:
      done = json.load(f)
    if (done.get("latent"), done.get("seed")) != (latent, seed):
      raise ValueError(f"{path}: rows of latent {done.get('latent')} seed "
                       f"{done.get('seed')}, asked for {latent} / {seed}")
    rows = {r["steps"]: r for r in done["rows"]}
  for s in sorted(set(steps)):
    if s in rows:
      continue
    result = vae.train_vae(obs, latent=latent, steps=s, seed=seed)
    rows[s] = {"steps": result.steps,
               "heldout_loss": heldout_loss(result.metrics, pixels),
               "recon_loss": result.metrics["recon_loss"],
               "kl": result.metrics["kl"],
               "train_seconds": round(result.train_time_s, 1)}
    log(f"[vae] {s} steps: held-out loss {rows[s]['heldout_loss']:.4f} "
        f"per pixel ({rows[s]['train_seconds']} s)")
    if path:
      files.write_json(path, {"latent": latent, "seed": seed,
                              "rows": [rows[k] for k in sorted(rows)]})
  return [rows[k] for k in sorted(rows)]


def plateau_steps(rows: list[dict[str, Any]], tolerance: float) -> int | None:
  """The fewest steps whose held-out loss is within `tolerance` (relative)
  of every longer run's; None when the last doubling still gained more
  (the loss has not plateaued within the sweep)."""
  losses = [r["heldout_loss"] for r in rows]
  for i, r in enumerate(rows[:-1]):
    best_later = min(losses[i + 1:])
    if losses[i] - best_later <= tolerance * losses[i]:
      return r["steps"]
  return None
