"""results.json says where it came from; the Table 1 suite refuses, reruns
or knowingly reuses a finished cell made by another commit or config."""

import json
import os
import re

import pytest

from experiments.configs import nav
from experiments.configs import table1_suite as suite_configs
from p2v_jax import files
from p2v_jax.data.sources import make_dataset
from p2v_jax.paper import table1_suite as suite_lib

COMMIT = "c" * 40


def tiny_config(arg="open_room_state,smoke"):
  config = nav.get_config(arg)
  config.local_metric.steps = 200
  config.local_metric.checkpoint_every = 200
  config.plan2vec.steps = 100
  config.plan2vec.checkpoint_every = 100
  config.eval.episodes = 20
  config.eval.vae_steps = 20
  config.quiet = True
  return config


def suite_config(stale="error", dqn=False):
  c = suite_configs.get_config("smoke")
  c.layouts, c.obs, c.seeds = ("open_room",), ("state",), (0,)
  c.dqn, c.sample_rollouts, c.cost_rollouts = dqn, (), ()
  c.baselines = ()  # provenance only: no baseline fits
  c.stale = stale
  return c


def make_suite(workdir, stale="error", dqn_fn=None):
  def get_config(arg):
    config = tiny_config(arg)
    config.figures = False
    return config
  return suite_lib.Suite(suite_config(stale, dqn=dqn_fn is not None),
                         str(workdir), get_config, make_dataset, None,
                         dqn_fn)


def test_provenance_differences():
  config = nav.get_config("c_maze_state")
  found = dict(files.provenance(config), commit="a" * 40)
  assert files.provenance_differences(found, config, "a" * 40) == []
  assert files.provenance_differences(found, config, "b" * 40) == [
      "commit aaaaaaaaaaaa != bbbbbbbbbbbb"]
  config.graph.radius = 2.0
  config.eval.baselines = ("random",)
  assert files.provenance_differences(found, config, "a" * 40) == [
      "config differs in eval.baselines, graph.radius"]
  # outside a git checkout both commits are None; no key: written before
  assert files.provenance_differences(dict(found, commit=None), found[
      "config"], None) == []
  assert files.provenance_differences({}, config, None) == [
      "no commit recorded", "no config recorded"]


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
  """One real (tiny) main cell run by the suite."""
  workdir = tmp_path_factory.mktemp("suite")
  suite = make_suite(workdir)
  (results,) = suite.main_cells()
  folder = os.path.join(str(workdir), "runs", "open_room_state", "seed0")
  return workdir, folder, suite.config("open_room", "state", 0), results


@pytest.mark.slow
def test_results_json_records_provenance(smoke_run):
  _, folder, config, results = smoke_run
  saved = files.read_json(os.path.join(folder, "results.json"))
  for got in (results, saved):
    assert re.fullmatch(r"[0-9a-f]{40}", got["commit"])
    assert isinstance(got["dirty"], bool)
    assert got["config"] == files.config_dict(config)
    assert got["config"]["family"] == "navigation"
    assert {"jax", "flax", "mujoco", "ogbench", "gymnasium"} <= set(
        got["versions"])
    assert all(isinstance(v, str) for v in got["versions"].values())
  assert saved["domain"] == "open_room"  # the layout, as before
  assert saved["dataset_sha256"] == files.npz_content_sha256(
      os.path.join(folder, "dataset.npz"))
  assert files.provenance_differences(saved, config, saved["commit"]) == []


@pytest.mark.slow
def test_suite_reads_its_own_cell_back(smoke_run, monkeypatch):
  """The next suite finds the real cell current and reuses it."""
  workdir, _, _, results = smoke_run
  if results["commit"] != files.git_commit()["commit"]:
    pytest.skip("a commit landed since the cell ran")
  monkeypatch.setattr(suite_lib.pipeline, "train_and_evaluate", no_pipeline)
  (again,) = make_suite(workdir).main_cells()
  assert json.dumps(again, sort_keys=True) == json.dumps(results,
                                                         sort_keys=True)


@pytest.fixture
def fixed_commit(monkeypatch):
  monkeypatch.setattr(files, "git_commit",
                      lambda root=None: {"commit": COMMIT, "dirty": False})


def fabricate_cell(workdir, commit=COMMIT, **config_changes):
  """A finished main cell (open_room state seed 0) as the suite finds it;
  returns its results.json path."""
  suite = make_suite(workdir)
  config = suite.config("open_room", "state", 0)
  for key, value in config_changes.items():
    config[key] = value
  folder = os.path.join(str(workdir), "runs", "open_room_state", "seed0")
  os.makedirs(folder)
  results = {"domain": "open_room", "obs": "state", "seed": 0,
             "success_rate": 0.25, "baselines": {}}
  if commit is not None:
    results.update(files.provenance(config), commit=commit)
  path = os.path.join(folder, "results.json")
  files.write_json(path, results)
  files.write_text(os.path.join(folder, "marker"), "old run")
  return path


def no_pipeline(*args, **kwargs):
  raise AssertionError("the pipeline ran")


@pytest.mark.parametrize("changes,needle", [
    (dict(commit="0" * 40), "commit 000000000000 != cccccccccccc"),
    (dict(seed=5), "config differs in seed"),
    (dict(commit=None), "no commit recorded"),  # written before provenance
])
def test_suite_refuses_a_stale_cell(tmp_path, fixed_commit, monkeypatch,
                                    changes, needle):
  path = fabricate_cell(tmp_path, **changes)
  monkeypatch.setattr(suite_lib.pipeline, "train_and_evaluate", no_pipeline)
  with pytest.raises(suite_lib.StaleCellError) as e:
    make_suite(tmp_path).main_cells()
  message = str(e.value)
  assert "\n" not in message
  assert message.startswith(path) and needle in message
  assert "config.stale" in message
  assert os.path.exists(path)  # nothing deleted


def test_suite_reuses_a_current_cell(tmp_path, fixed_commit, monkeypatch):
  fabricate_cell(tmp_path)
  monkeypatch.setattr(suite_lib.pipeline, "train_and_evaluate", no_pipeline)
  (cell,) = make_suite(tmp_path).main_cells()
  assert cell["success_rate"] == 0.25


def test_suite_reuses_a_stale_cell_when_told(tmp_path, fixed_commit,
                                             monkeypatch, capsys):
  fabricate_cell(tmp_path, commit="0" * 40)
  monkeypatch.setattr(suite_lib.pipeline, "train_and_evaluate", no_pipeline)
  (cell,) = make_suite(tmp_path, stale="reuse").main_cells()
  assert cell["success_rate"] == 0.25
  assert "reusing a stale cell" in capsys.readouterr().err


def test_suite_reruns_a_stale_cell_when_told(tmp_path, fixed_commit,
                                             monkeypatch):
  path = fabricate_cell(tmp_path, commit="0" * 40)
  calls = []

  def fake_run(config, workdir, *args, **kwargs):
    calls.append(workdir)
    # the stale cell's folder went first (else write_config would refuse)
    assert not os.path.exists(os.path.join(workdir, "marker"))
    os.makedirs(workdir, exist_ok=True)
    results = dict(domain="open_room", obs="state", seed=0,
                   success_rate=0.75, baselines={},
                   **files.provenance(config))
    files.write_json(os.path.join(workdir, "results.json"), results)
    return results

  monkeypatch.setattr(suite_lib.pipeline, "train_and_evaluate", fake_run)
  (cell,) = make_suite(tmp_path, stale="rerun").main_cells()
  assert cell["success_rate"] == 0.75 and len(calls) == 1
  assert calls[0] == os.path.dirname(path)
  # now current: the default accepts it
  monkeypatch.setattr(suite_lib.pipeline, "train_and_evaluate", no_pipeline)
  (cell,) = make_suite(tmp_path).main_cells()
  assert cell["success_rate"] == 0.75


def test_suite_checks_dqn_cells(tmp_path, fixed_commit):
  rows = []

  def fake_dqn(layout, n_rollouts, seed, workdir, obs="state", **options):
    rows.append((layout, n_rollouts, seed, obs, options))
    os.makedirs(workdir, exist_ok=True)
    return {"success_rate": 0.5}

  suite = make_suite(tmp_path, dqn_fn=fake_dqn)
  row = suite.dqn_run("open_room", 10, 0)
  assert row["commit"] == COMMIT and row["config"]["n_rollouts"] == 10
  assert set(rows[0][4]) == {"reach_threshold", "updates_per_step",
                             "num_envs"}
  path = os.path.join(str(tmp_path), "runs", "dqn", "open_room_n10_seed0.json")
  assert make_suite(tmp_path, dqn_fn=fake_dqn).dqn_run(
      "open_room", 10, 0) == files.read_json(path)
  assert len(rows) == 1
  # a DQN cell of another commit (or none: written before provenance)
  old = dict(files.read_json(path), commit="0" * 40)
  files.write_json(path, old)
  with pytest.raises(suite_lib.StaleCellError, match="open_room_n10_seed0"):
    make_suite(tmp_path, dqn_fn=fake_dqn).dqn_run("open_room", 10, 0)
  assert make_suite(tmp_path, "reuse", fake_dqn).dqn_run(
      "open_room", 10, 0)["commit"] == "0" * 40
  row = make_suite(tmp_path, "rerun", fake_dqn).dqn_run("open_room", 10, 0)
  assert row["commit"] == COMMIT and len(rows) == 2


def test_bad_stale_option():
  with pytest.raises(ValueError, match="config.stale"):
    make_suite("/nonexistent", stale="maybe")
