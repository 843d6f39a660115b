"""End to end: the pipeline learns, never reads pos, and rejects bad input."""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from p2v_jax.data.sources import make_dataset
from experiments.configs import nav
from p2v_jax import pipeline
from p2v_jax.baselines import registry
from p2v_jax.data.dataset import DataError, TrajectoryDataset

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def tiny_config(**overrides):
  config = nav.get_config("c_maze_state,smoke")
  config.quiet = True
  for key, value in overrides.items():
    node = config
    *parents, leaf = key.split(".")
    for p in parents:
      node = node[p]
    node[leaf] = value
  return config


SHORT = {"local_metric.steps": 600, "plan2vec.steps": 500,
         "controller.steps": 250}
# a few closed-loop-v1 episodes, for the results.json key (not a score)
CLOSED_LOOP = {"eval.closed_loop_episodes": 6, "eval.closed_loop_steps": 60}


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
  workdir = str(tmp_path_factory.mktemp("smoke"))
  # under a third of the smoke config's training (measured: success 1.00,
  # random 0.08, sptm_1step 0.31, metric accuracy 0.965; 1000 / 1000: 0.98;
  # 2000 / 2000: 0.995)
  config = tiny_config(**SHORT, **CLOSED_LOOP)
  results = pipeline.train_and_evaluate(config, workdir, make_dataset)
  return workdir, results


@pytest.mark.slow
def test_smoke_run_learns(smoke_run):
  _, results = smoke_run
  base = results["baselines"]
  # An untrained Phi of the same architecture, and greedy on the local
  # metric itself, are the floor; trained Plan2Vec must clear them by far.
  assert results["success_rate"] >= base["random"] + 0.2
  assert results["success_rate"] >= base["sptm_1step"] + 0.4
  assert results["success_rate"] >= 0.8
  assert results["local_metric"]["accuracy"] >= 0.9
  assert results["graph"]["components"] == 1


@pytest.mark.slow
def test_closed_loop_reevaluation_updates_results_json(smoke_run, tmp_path):
  # other closed-loop settings on a finished run: closed_loop.json, and with
  # update_results results.json's closed_loop; never for a validation seed
  # pylint: disable-next=import-outside-toplevel
  from p2v_jax.eval import closed_loop
  workdir = str(tmp_path / "run")
  shutil.copytree(smoke_run[0], workdir)
  with open(os.path.join(workdir, "results.json")) as f:
    before = json.load(f)
  config = tiny_config(**SHORT, **CLOSED_LOOP)
  config.eval.closed_loop_episodes = 4
  config.controller.max_offset = 1
  validation = config.copy_and_resolve_references()
  validation.eval.closed_loop_seed = 999
  with pytest.raises(ValueError, match="validation seed"):
    closed_loop.evaluate_workdir(validation, workdir, update_results=True)
  result = closed_loop.evaluate_workdir(config, workdir, update_results=True)
  with open(os.path.join(workdir, "results.json")) as f:
    after = json.load(f)
  loop = after.pop("closed_loop")
  assert loop["episodes"] == 4 and result["episodes"] == 4
  assert loop["success_rate"] == result["success_rate"]
  assert loop["evaluated"]["controller"]["max_offset"] == 1
  assert after == {k: v for k, v in before.items() if k != "closed_loop"}


@pytest.mark.slow
def test_smoke_run_writes_the_workdir_contract(smoke_run):
  workdir, results = smoke_run
  for key in ("domain", "obs", "method", "protocol", "seed", "success_rate",
              "success_ci95", "episodes", "path_ratio", "baselines", "graph",
              "local_metric", "timings_s"):
    assert key in results
  with open(os.path.join(workdir, "results.json")) as f:
    assert json.load(f)["success_rate"] == results["success_rate"]
  loop = results["closed_loop"]
  assert set(loop) >= {"success_rate", "episodes", "success_ci95"}
  assert loop["episodes"] == 6 and loop["protocol"] == "closed-loop-v1"
  low, high = loop["success_ci95"]
  assert 0.0 <= low <= loop["success_rate"] <= high <= 1.0
  assert 0 <= loop["mean_steps"] <= 60
  assert "eval_closed_loop" in results["timings_s"]
  assert results["devices"] == 1 and results["processes"] == 1
  assert 0.0 <= results["feasible_success_rate"] <= results["success_rate"]
  assert 0.0 <= results["feasible_hop_fraction"] <= 1.0
  config = tiny_config(**SHORT, **CLOSED_LOOP)
  emb = np.load(os.path.join(workdir, "embedding.npy"))
  assert emb.dtype == np.float32
  assert emb.shape == (config.data.n_rollouts * config.data.rollout_len,
                       config.plan2vec.latent)
  with open(os.path.join(workdir, "metrics.jsonl")) as f:
    rows = [json.loads(line) for line in f]
  assert {r["stage"] for r in rows} == {"local_metric", "plan2vec",
                                       "controller"}
  assert os.path.isdir(os.path.join(workdir, "checkpoints", "local_metric"))
  assert os.path.isdir(os.path.join(workdir, "checkpoints", "plan2vec"))
  for name in ("local_metric_vs_distance", "graph", "value_map", "embedding",
               "plans"):
    assert os.path.getsize(os.path.join(workdir, "figures", name + ".png"))
  with open(os.path.join(workdir, "config.json")) as f:
    assert json.load(f)["seed"] == 0
  # every configured baseline, fitted by the registry, scored and noted
  assert set(results["baselines"]) == set(config.eval.baselines)
  assert set(results["baseline_notes"]) == set(config.eval.baselines)
  assert "ground truth" in results["baseline_notes"]["oracle"]
  assert set(results["vae"]) >= {"latent", "steps", "heldout"}
  assert os.path.exists(os.path.join(workdir, "vae_embedding.npy"))
  assert "baselines" in results["timings_s"]


def test_unknown_baseline_is_refused_before_any_fit():
  # "dijkstra" is now only "sptm_full"
  with pytest.raises(ValueError, match="dijkstra"):
    registry.fit_all(["sptm_1step", "dijkstra"], config=None, dataset=None,
                     train_dataset=None, metric=None, lm_params=None,
                     workdir="")


@pytest.mark.slow
def test_training_never_reads_pos(tmp_path):
  """Scrambling the ground truth leaves the learned embedding unchanged."""
  config = tiny_config(**{"local_metric.steps": 200, "plan2vec.steps": 100,
                          "figures": False, "eval.episodes": 20,
                          "eval.baselines": ()})
  ds = make_dataset(config)
  paths = []
  for name, pos in (("true", ds.pos),
                    ("scrambled", np.random.default_rng(0).permutation(
                        ds.pos).astype(np.float32))):
    data_path = str(tmp_path / f"{name}.npz")
    TrajectoryDataset(obs=ds.obs, traj_id=ds.traj_id, t=ds.t, pos=pos,
                      meta=ds.meta).save(data_path)
    config.data_path = data_path
    workdir = str(tmp_path / name)
    pipeline.train_and_evaluate(config, workdir)
    paths.append(os.path.join(workdir, "embedding.npy"))
  with open(paths[0], "rb") as a, open(paths[1], "rb") as b:
    assert a.read() == b.read()


def _run_binary(tmp_path, *flags):
  workdir = tmp_path / "wd"
  cmd = [sys.executable, "-m", "experiments.run",
         "--config=experiments/configs/nav.py:c_maze_state,smoke",
         f"--workdir={workdir}", "--config.quiet=True", *flags]
  proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True,
                        check=False,
                        timeout=300)
  return proc, workdir


def _write_bad_datasets(tmp_path):
  good = TrajectoryDataset(
      obs=np.zeros((20, 2), np.float32),
      traj_id=np.repeat(np.arange(2), 10).astype(np.int32),
      t=np.tile(np.arange(10), 2).astype(np.int32))
  path = tmp_path / "good.npz"
  good.save(path)
  raw = path.read_bytes()
  (tmp_path / "truncated.npz").write_bytes(raw[: len(raw) // 2])
  obs = good.obs.copy()
  obs[3, 1] = np.nan
  np.savez(tmp_path / "nan.npz", obs=obs, traj_id=good.traj_id, t=good.t)
  np.savez(tmp_path / "nokeys.npz", observations=good.obs)
  np.savez(tmp_path / "dtype.npz", obs=good.obs.astype(np.float64),
           traj_id=good.traj_id, t=good.t)
  (tmp_path / "bad.json").write_text('{"name": "x", "walls": [')
  (tmp_path / "full.json").write_text(json.dumps(
      {"name": "full", "walls": [{"center": [0, 0],
                                  "half_size": [0.28, 0.28]}]}))


BAD_INPUTS = [("data_path", "{d}/missing.npz", "missing.npz"),
              ("data_path", "{d}/truncated.npz", "truncated.npz"),
              ("data_path", "{d}/nan.npz", "NaN"),
              ("data_path", "{d}/nokeys.npz", "missing key"),
              ("data_path", "{d}/dtype.npz", "float64"),
              ("layout", "no_such_layout", "no_such_layout"),
              ("layout", "{d}/bad.json", "bad.json"),
              ("layout", "{d}/full.json", "free space")]


@pytest.mark.slow
def test_bad_input_one_line_error_from_the_binary(tmp_path):
  """The binary turns the pipeline's error into one line and exit 1 (one
  case: each binary start imports JAX for ~5 s; the cases below run the
  same code in this process)."""
  _write_bad_datasets(tmp_path)
  proc, workdir = _run_binary(tmp_path,
                              f"--config.data_path={tmp_path}/truncated.npz")
  assert proc.returncode != 0
  lines = [l for l in proc.stderr.strip().splitlines() if l.strip()]
  assert len(lines) == 1, proc.stderr
  assert lines[0].startswith("error: ") and "truncated.npz" in lines[0]
  assert not (workdir / "results.json").exists()
  assert not (workdir / "dataset.npz").exists()


@pytest.mark.parametrize("key,value,needle", BAD_INPUTS)
def test_bad_input_one_line_error(tmp_path, key, value, needle):
  """What experiments.run prints as `error: <message>`: one line naming the
  file and the problem, raised before anything is written."""
  _write_bad_datasets(tmp_path)
  config = nav.get_config("c_maze_state,smoke")
  config.quiet = True
  config[key] = value.format(d=tmp_path)
  workdir = tmp_path / "wd"
  with pytest.raises((DataError, ValueError)) as err:
    pipeline.train_and_evaluate(config, str(workdir), make_dataset)
  message = str(err.value)
  assert needle in message and "\n" not in message, message
  assert not (workdir / "results.json").exists()
  assert not (workdir / "dataset.npz").exists()


def test_a_workdir_from_before_a_config_key_existed_stays_current(tmp_path):
  # config.json written before graph.search existed: current at its default
  # ("all_pairs"), stale at any other value
  config = nav.get_config("c_maze_state,smoke")
  pipeline.write_config(config, str(tmp_path))
  path = tmp_path / "config.json"
  old = json.loads(path.read_text())
  del old["graph"]["search"], old["graph"]["num_candidates"]
  path.write_text(json.dumps(old))
  pipeline.write_config(config, str(tmp_path), check_only=True)
  other = config.copy_and_resolve_references()
  other.graph.search = "candidates"
  with pytest.raises(ValueError, match="differs in"):
    pipeline.write_config(other, str(tmp_path), check_only=True)


def test_closed_loop_outside_navigation_fails_before_training(tmp_path):
  """Rope and StreetLearn have no simulator: their configs run no closed
  loop, and asking for one fails at once, writing nothing."""
  from experiments.configs import rope, streetlearn  # pylint: disable=import-outside-toplevel
  for config in (rope.get_config("smoke"),
                 streetlearn.get_config("small,smoke")):
    assert config.eval.closed_loop_episodes == 0
    config.eval.closed_loop_episodes = 5
    with pytest.raises(ValueError, match="has none"):
      pipeline.train_and_evaluate(config, str(tmp_path / config.family))
    assert not (tmp_path / config.family).exists()
