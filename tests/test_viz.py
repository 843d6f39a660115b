"""Tests for p2v_jax.plots.figures: every figure writes a valid PNG, atomically."""

import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from p2v_jax.plots import canvas
from p2v_jax.plots import figures as viz

WALLS = np.array([[[0.0, 0.05], [0.02, 0.18]],
                  [[0.14, -0.1], [0.1, 0.02]]])  # [2, 2, 2]


def _pos(n, seed=0):
  """Random positions inside the arena, float [n, 2]."""
  rng = np.random.default_rng(seed)
  return rng.uniform(-0.25, 0.25, size=(n, 2))


def _check_png(path, folder):
  """Asserts `path` is a non-empty RGBA/RGB PNG and `folder` holds no temp."""
  assert os.path.isfile(path)
  assert os.path.getsize(path) > 0
  with Image.open(path) as im:
    assert im.format == 'PNG'
    assert im.mode in ('RGB', 'RGBA')
    w, h = im.size
    assert w > 100 and h > 100
  leftovers = [f for f in os.listdir(folder)
               if f.startswith('.') or f.endswith('.tmp')]
  assert not leftovers, leftovers


def test_imports_neither_jax_nor_pyplot():
  # Load the module file on its own in a fresh interpreter, so that whatever
  # the package __init__ imports does not count.
  code = (
      'import importlib.util, sys\n'
      f'spec = importlib.util.spec_from_file_location("v", {viz.__file__!r})\n'
      'mod = importlib.util.module_from_spec(spec)\n'
      'spec.loader.exec_module(mod)\n'
      'bad = [m for m in sys.modules\n'
      '       if m == "jax" or m.startswith("jax.")\n'
      '       or m == "matplotlib.pyplot"]\n'
      'assert not bad, bad\n')
  subprocess.run([sys.executable, '-c', code], check=True)


@pytest.mark.parametrize('with_labels', [False, True])
def test_local_metric_vs_distance(tmp_path, with_labels):
  rng = np.random.default_rng(1)
  m = 500
  dist = rng.uniform(0.0, 0.4, size=m)
  score = np.minimum(2.0, dist * 20 + rng.normal(0, 0.1, size=m))
  labels = np.digitize(dist, [0.01, 0.05]) if with_labels else None
  out = viz.plot_local_metric_vs_distance(
      tmp_path / 'metric.png', dist, score, threshold=1.1, labels=labels)
  assert out == str(tmp_path / 'metric.png')
  _check_png(out, tmp_path)


def test_local_metric_hexbin_large(tmp_path):
  rng = np.random.default_rng(2)
  m = viz._HEXBIN_MIN_POINTS + 10
  dist = rng.uniform(0.0, 0.4, size=m)
  score = np.minimum(2.0, dist * 20)
  score[0] = np.nan  # non-finite entries are dropped
  out = viz.plot_local_metric_vs_distance(tmp_path / 'm.png', dist, score)
  _check_png(out, tmp_path)


def _graph(n=200, e=600, seed=3):
  rng = np.random.default_rng(seed)
  src = rng.integers(0, n, size=e)
  dst = rng.integers(0, n, size=e)
  cross = rng.random(e) < 0.3
  return _pos(n, seed), src, dst, cross


def test_plot_graph(tmp_path):
  pos, src, dst, cross = _graph()
  out = viz.plot_graph(tmp_path / 'graph.png', pos, src, dst, cross,
                       walls=WALLS)
  _check_png(out, tmp_path)


def test_plot_graph_subsampled_is_deterministic(tmp_path):
  pos, src, dst, cross = _graph()
  a = viz.plot_graph(tmp_path / 'a.png', pos, src, dst, cross, walls=WALLS,
                     max_edges=50, seed=7)
  b = viz.plot_graph(tmp_path / 'b.png', pos, src, dst, cross, walls=WALLS,
                     max_edges=50, seed=7)
  _check_png(a, tmp_path)
  _check_png(b, tmp_path)
  with Image.open(a) as ia, Image.open(b) as ib:
    assert np.array_equal(np.asarray(ia), np.asarray(ib))


def test_plot_graph_no_walls_no_edges(tmp_path):
  pos = _pos(10)
  empty = np.zeros(0, dtype=np.int64)
  out = viz.plot_graph(tmp_path / 'g.png', pos, empty, empty,
                       np.zeros(0, dtype=bool), walls=np.zeros((0, 2, 2)))
  _check_png(out, tmp_path)


def test_plot_value_map(tmp_path):
  pos = _pos(300)
  goal = np.array([-0.2, -0.2])
  value = np.linalg.norm(pos - goal, axis=1)
  value[:5] = np.inf  # unreachable nodes
  out = viz.plot_value_map(tmp_path / 'value.png', pos, value, goal,
                           walls=WALLS, title='Cost-to-go, test')
  _check_png(out, tmp_path)


@pytest.mark.parametrize('d', [1, 2, 5])
def test_plot_embedding(tmp_path, d):
  pos = _pos(250)
  rng = np.random.default_rng(d)
  emb = np.concatenate([pos, rng.normal(size=(250, 3))], axis=1)[:, :d]
  out = viz.plot_embedding(tmp_path / f'emb{d}.png', emb, pos, walls=WALLS)
  _check_png(out, tmp_path)
  with Image.open(out) as im:
    assert im.size[0] > im.size[1]  # two side-by-side panels


def test_pca_recovers_plane():
  pos = _pos(100)
  rot = np.linalg.qr(np.random.default_rng(0).normal(size=(5, 5)))[0]
  emb = np.concatenate([pos, np.zeros((100, 3))], axis=1) @ rot
  proj, explained = canvas.pca2(emb, pos)
  assert proj.shape == (100, 2)
  np.testing.assert_allclose(explained.sum(), 1.0, atol=1e-9)
  # Projection is pos up to a rotation: pairwise distances are preserved.
  dp = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
  dq = np.linalg.norm(proj[:, None] - proj[None], axis=-1)
  np.testing.assert_allclose(dp, dq, atol=1e-9)


def test_plot_plans(tmp_path):
  pos = _pos(100)
  paths = [np.array([0, 5, 9, 12]), np.array([3, 4]), np.array([], int)]
  goals = np.array([12, 50, 7])
  successes = np.array([True, False, False])
  out = viz.plot_plans(tmp_path / 'plans.png', pos, paths, goals, successes,
                       walls=WALLS)
  _check_png(out, tmp_path)


def test_writes_into_new_subfolder_and_overwrites(tmp_path):
  target = tmp_path / 'a' / 'b' / 'value.png'
  pos = _pos(50)
  value = pos[:, 0]
  out = viz.plot_value_map(target, pos, value, pos[0])
  _check_png(out, target.parent)
  out = viz.plot_value_map(target, pos, -value, pos[1])  # overwrite
  _check_png(out, target.parent)
  assert sorted(os.listdir(target.parent)) == ['value.png']


def test_failed_render_leaves_no_temp(tmp_path, monkeypatch):
  def boom(*args, **kwargs):
    raise RuntimeError('render failed')

  monkeypatch.setattr(canvas.Figure, 'savefig', boom)
  with pytest.raises(RuntimeError):
    viz.plot_value_map(tmp_path / 'v.png', _pos(10), np.zeros(10),
                       np.zeros(2))
  assert os.listdir(tmp_path) == []


def test_bad_shapes_raise(tmp_path):
  with pytest.raises(ValueError):
    viz.plot_value_map(tmp_path / 'v.png', _pos(10), np.zeros(9),
                       np.zeros(2))
  with pytest.raises(ValueError):
    viz.plot_graph(tmp_path / 'g.png', _pos(10), [0, 1], [1], [False, True])
  with pytest.raises(ValueError):
    viz.plot_embedding(tmp_path / 'e.png', np.zeros((9, 3)), _pos(10))

