"""The VAE convergence sweep: rows, resume, plateau rule."""

import json
import types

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


def test_sweep_trains_each_length_once_and_resumes(tmp_path, monkeypatch):
  trained = []

  def fake_train_vae(obs, *, latent, steps, seed):
    """A stand-in for vae.train_vae: the loss falls with the steps."""
    trained.append(steps)
    return types.SimpleNamespace(
        steps=steps, train_time_s=0.5,
        metrics={"elbo": -obs[0].size * (0.4 - steps / 1e4),
                 "recon_loss": 0.3, "kl": 8.0 + latent + seed})

  monkeypatch.setattr(vae_convergence.vae, "train_vae", fake_train_vae)
  obs = np.zeros((40, 16, 16), np.uint8)
  path = str(tmp_path / "curve.json")
  rows = vae_convergence.sweep_steps(obs, [10, 5], latent=2, seed=0,
                                     path=path, log=lambda _: None)
  assert [r["steps"] for r in rows] == [5, 10] and trained == [5, 10]
  assert rows[0]["heldout_loss"] == pytest.approx(0.4 - 5 / 1e4)
  with open(path) as f:
    assert [r["steps"] for r in json.load(f)["rows"]] == [5, 10]
  again = vae_convergence.sweep_steps(obs, [5, 10, 20], latent=2, seed=0,
                                      path=path, log=lambda _: None)
  assert trained == [5, 10, 20]  # only the new length trained
  assert again[:2] == rows
  with pytest.raises(ValueError, match="seed"):
    vae_convergence.sweep_steps(obs, [5], latent=2, seed=1, path=path)
  with pytest.raises(ValueError, match="positive"):
    vae_convergence.sweep_steps(obs, [0], latent=2, seed=0)
