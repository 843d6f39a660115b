"""Every evaluation baseline by name: how it is fitted and how it plans.

A baseline is a `fit(FitInputs) -> Fitted` in a file of p2v_jax/baselines/
and one line of BASELINES. The pipeline fits `config.eval.baselines` after
Plan2Vec (`fit_all`); eval.clean_v1.evaluate_run only scores the fitted
baselines, on Plan2Vec's graph and test pairs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import dataclasses
from typing import Any

import ml_collections

from p2v_jax.baselines import simple
from p2v_jax.baselines import vae
from p2v_jax.baselines.base import FitInputs, Fitted
from p2v_jax.data.dataset import TrajectoryDataset
from p2v_jax.local_metric import LocalMetric


@dataclasses.dataclass(frozen=True)
class Entry:
  """How to fit one baseline; `uses_ground_truth` entries (evaluation-only
  context, labelled so in their note) get the dataset with `pos`."""

  fit: Callable[[FitInputs], Fitted]
  uses_ground_truth: bool = False


BASELINES: dict[str, Entry] = {
    "sptm_1step": Entry(simple.fit_sptm_1step),
    "sptm_full": Entry(simple.fit_sptm_full),
    "random": Entry(simple.fit_random),
    "oracle": Entry(simple.fit_oracle, uses_ground_truth=True),
    "vae": Entry(vae.fit),
}


def fit_all(names: Sequence[str], *, config: ml_collections.ConfigDict,
            dataset: TrajectoryDataset, train_dataset: TrajectoryDataset,
            metric: LocalMetric, lm_params: Any,
            workdir: str, mesh: Any = None) -> dict[str, Fitted]:
  """Fits the named baselines, in order.

  Args:
    names: keys of BASELINES (config.eval.baselines).
    dataset: the run's data with ground truth, given only to entries that
      use it; `train_dataset` (the same without it) goes to the rest.
    metric, lm_params: the run's trained local metric.
    workdir: where baselines keep caches and figures.
    mesh: the data mesh networks train on (None: one device).

  Returns:
    name -> Fitted, in the order of `names`.
  """
  unknown = [n for n in names if n not in BASELINES]
  if unknown:
    raise ValueError(f"unknown baseline(s) {unknown}; known: "
                     f"{sorted(BASELINES)}")
  fitted = {}
  for name in names:
    entry = BASELINES[name]
    fitted[name] = entry.fit(FitInputs(
        config=config,
        dataset=dataset if entry.uses_ground_truth else train_dataset,
        metric=metric, lm_params=lm_params, workdir=workdir, mesh=mesh))
  return fitted
