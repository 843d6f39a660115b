"""The VAE convergence sweep: rows, resume, plateau rule."""

import json

import numpy as np
import pytest

from p2v_jax.baselines import vae_convergence


def rows_of(losses, steps=(100, 200, 400, 800)):
  return [{"steps": s, "heldout_loss": v} for s, v in zip(steps, losses)]


def test_plateau_is_the_first_step_count_within_tolerance_of_later_ones():
  assert vae_convergence.plateau_steps(rows_of([0.40, 0.36, 0.358, 0.357]),
                                       0.01) == 200
  # still falling by more than 1 % at the last doubling: no plateau
  assert vae_convergence.plateau_steps(rows_of([0.40, 0.36, 0.34, 0.30]),
                                       0.01) is None
  # a later dip counts against an earlier plateau
  assert vae_convergence.plateau_steps(rows_of([0.40, 0.36, 0.359, 0.30]),
                                       0.01) is None


def test_sweep_trains_each_length_once_and_resumes(tmp_path):
  obs = np.random.default_rng(0).integers(0, 256, (40, 16, 16)).astype(
      np.uint8)
  path = str(tmp_path / "curve.json")
  rows = vae_convergence.sweep_steps(obs, [10, 5], latent=2, seed=0,
                                     path=path, log=lambda _: None)
  assert [r["steps"] for r in rows] == [5, 10]
  assert all(np.isfinite(r["heldout_loss"]) and r["heldout_loss"] > 0
             for r in rows)
  with open(path) as f:
    assert [r["steps"] for r in json.load(f)["rows"]] == [5, 10]
  seen = []
  again = vae_convergence.sweep_steps(obs, [5, 10], latent=2, seed=0,
                                      path=path, log=seen.append)
  assert again == rows and not seen  # nothing retrained
  with pytest.raises(ValueError, match="seed"):
    vae_convergence.sweep_steps(obs, [5], latent=2, seed=1, path=path)
