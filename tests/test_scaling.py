"""The scaling curves' pieces (p2v_jax/paper/scaling.py)."""

import numpy as np

from p2v_jax.paper import scaling
from p2v_jax.plots import scaling_figure


def _tiny_states(n=300):
  rng = np.random.default_rng(0)
  obs = rng.uniform(-0.25, 0.25, (n, 2)).astype(np.float32)
  node = np.arange(n)
  prev = np.where(node % 10 > 0, node - 1, -1)
  nxt = np.where((node + 1) % 10 > 0, node + 1, -1)
  return obs, prev, nxt


def test_measure_point_times_every_stage_and_skips_past_the_limits():
  obs, prev, nxt = _tiny_states()
  out = scaling.measure_point(obs, prev, nxt, search_max=1000, knn_max=100,
                              num_neighbors=16, p2v_steps=2)
  assert set(out) == set(scaling.STAGES)
  for stage in scaling.STAGES:
    row = out[stage]
    assert row["n"] == 300
    if stage == "knn_embedding":
      assert row["skipped"] == "N > knn_max = 100" and "seconds" not in row
    else:
      assert row["seconds"] > 0 and row["peak_rss_mib"] > 50
  assert out["graph_build"]["inputs"] == "the search's lists"
  synthetic = scaling.measure_point(obs, prev, nxt, search_max=100,
                                    stages=("neighbor_search", "graph_build"),
                                    num_neighbors=16)
  assert "skipped" in synthetic["neighbor_search"]
  assert synthetic["graph_build"]["inputs"].startswith("synthetic")


def test_exponents_are_fitted_on_the_large_sizes(tmp_path):
  # quadratic search, linear step; a small size off the curve is left out
  points = [{"n": n, "stages": {
      "neighbor_search": {"seconds": 3e-9 * n**2 + (5.0 if n < 1e4 else 0),
                          "peak_rss_mib": 500.0},
      "plan2vec_step": {"seconds": 2e-6 * n, "peak_rss_mib": 600.0}}}
            for n in (1_000, 10_000, 30_000, 100_000)]
  fits = scaling.fit_exponents(points)
  assert abs(fits["neighbor_search"]["exponent"] - 2.0) < 1e-9
  assert fits["neighbor_search"]["fitted_on_n"] == [10_000, 30_000, 100_000]
  assert abs(fits["plan2vec_step"]["exponent"] - 1.0) < 1e-9
  assert "knn_embedding" not in fits
  one = scaling.extrapolate(fits["plan2vec_step"], 1e7)
  assert abs(one - 20.0) < 1e-6
  assert abs(scaling.extrapolate(fits["plan2vec_step"], 1e7, 8) - 2.5) < 1e-6
  report = {"by_n": points, "fits": fits, "device_n": 10_000,
            "by_devices": [{"devices": d, "stages": {
                "plan2vec_step": {"seconds": 0.1 * d}}} for d in (1, 2)]}
  path = scaling_figure.plot_scaling(str(tmp_path / "s.png"), report)
  with open(path, "rb") as f:
    assert f.read(8) == b"\x89PNG\r\n\x1a\n"
