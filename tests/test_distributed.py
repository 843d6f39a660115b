"""Multi-process runs (p2v_jax/distributed.py, experiments.launch) and
damaged checkpoints (p2v_jax/checkpoint.py)."""

import filecmp
import os
import socket
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from p2v_jax import checkpoint as ckpt_lib
from p2v_jax import distributed
from p2v_jax import files
from p2v_jax.paper import kill_resume

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# a tiny c_maze state run: 200 frames, short trainings (a damaged newest
# checkpoint on a 2-process run is experiments.resume_check's, RESULTS.md)
TINY = ["--config=experiments/configs/nav.py:c_maze_state,smoke",
        "--config.data.n_rollouts=20",
        "--config.local_metric.steps=100",
        "--config.local_metric.steps_per_call=50",
        "--config.local_metric.checkpoint_every=50",
        "--config.plan2vec.steps=50", "--config.plan2vec.steps_per_call=25",
        "--config.plan2vec.checkpoint_every=25",
        "--config.eval.episodes=20", "--config.eval.baselines=('random',)",
        # the closed loop's controller trains outside the mesh, in every
        # process: its checkpoints are process-local arrays
        "--config.eval.closed_loop_episodes=4",
        "--config.eval.closed_loop_steps=60", "--config.controller.steps=250",
        "--config.figures=False", "--config.quiet=True"]


def test_settings_come_from_arguments_then_the_environment(monkeypatch):
  for name in (distributed.ADDRESS_ENV, distributed.NUM_PROCESSES_ENV,
               distributed.PROCESS_ID_ENV):
    monkeypatch.delenv(name, raising=False)
  unset = distributed.settings_from_env()
  assert unset == {"coordinator_address": None, "num_processes": None,
                   "process_id": None}
  assert not distributed.wanted(unset)
  monkeypatch.setenv(distributed.ADDRESS_ENV, "host0:1234")
  monkeypatch.setenv(distributed.NUM_PROCESSES_ENV, "4")
  monkeypatch.setenv(distributed.PROCESS_ID_ENV, "0")
  from_env = distributed.settings_from_env()
  assert from_env == {"coordinator_address": "host0:1234",
                      "num_processes": 4, "process_id": 0}
  assert distributed.wanted(from_env)
  given = distributed.settings_from_env("other:1", 2, 1)
  assert given == {"coordinator_address": "other:1", "num_processes": 2,
                   "process_id": 1}
  monkeypatch.setenv(distributed.NUM_PROCESSES_ENV, "two")
  with pytest.raises(ValueError, match="JAX_NUM_PROCESSES='two'"):
    distributed.settings_from_env()
  with pytest.raises(ValueError, match=r"process_id 2 is not in \[0, 2\)"):
    distributed.initialize("localhost:1", num_processes=2, process_id=2)


def test_one_process_is_the_writer_and_gathers_locally(tmp_path):
  assert distributed.process_count() == 1 and distributed.is_writer()
  distributed.barrier("alone")  # returns at once
  files.write_text(tmp_path / "a.txt", "written")
  assert (tmp_path / "a.txt").read_text() == "written"
  out = distributed.to_host({"x": jnp.arange(3)})
  assert isinstance(out["x"], np.ndarray) and out["x"].tolist() == [0, 1, 2]


def _save_two(directory):
  ckpt = ckpt_lib.Checkpointer(directory)
  for step in (1, 2):
    ckpt.save(step, {"w": jnp.full((256,), float(step))})
  ckpt.close()


def _data_file(step_dir):
  found = [os.path.join(root, n) for root, _, names in os.walk(step_dir)
           for n in names if n != ckpt_lib.MANIFEST]
  return max(found, key=os.path.getsize)


@pytest.mark.parametrize("fault", ["truncated", "overwritten", "missing"])
def test_a_damaged_latest_checkpoint_is_set_aside(tmp_path, capfd, fault):
  directory = str(tmp_path / "ckpt")
  _save_two(directory)
  assert ckpt_lib.damage(os.path.join(directory, "2")) is None
  victim = _data_file(os.path.join(directory, "2"))
  size = os.path.getsize(victim)
  if fault == "truncated":
    with open(victim, "r+b") as f:
      f.truncate(size // 2)
  elif fault == "overwritten":
    with open(victim, "r+b") as f:
      f.write(b"\0" * min(size, 16) if f.read(1) != b"\0" else b"\1" * 16)
  else:
    os.remove(victim)
  capfd.readouterr()
  ckpt = ckpt_lib.Checkpointer(directory)
  lines = capfd.readouterr().err.strip().splitlines()
  assert len(lines) == 1, lines
  assert lines[0].startswith(f"warning: checkpoint {directory}/2 is damaged")
  assert lines[0].endswith("resuming from step 1")
  assert ckpt.damaged_steps == [2] and ckpt.latest_step() == 1
  restored = ckpt.restore(1, {"w": jnp.zeros(256)})
  assert float(restored["w"][0]) == 1.0
  ckpt.save(2, {"w": jnp.full((256,), 5.0)})  # the step is written again
  ckpt.close()
  assert len(os.listdir(directory + ".damaged")) == 1
  again = ckpt_lib.Checkpointer(directory)  # nothing left to set aside
  assert again.damaged_steps == [] and again.latest_step() == 2


def test_checkpoints_without_a_manifest_are_trusted(tmp_path):
  directory = str(tmp_path / "ckpt")
  _save_two(directory)
  os.remove(os.path.join(directory, "2", ckpt_lib.MANIFEST))
  assert ckpt_lib.Checkpointer(directory).latest_step() == 2


def _run(args, env_extra=None, launch=0):
  env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"),
             **(env_extra or {}))
  cmd = [sys.executable, "-m", "experiments.run", *args]
  if launch:
    cmd = [sys.executable, "-m", "experiments.launch",
           f"--num_processes={launch}", "--", *args]
  proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True,
                        text=True, timeout=600, check=False)
  assert proc.returncode == 0, proc.stderr[-3000:]
  return proc


@pytest.mark.slow
def test_two_processes_match_one_process_on_two_devices(tmp_path):
  one, two = str(tmp_path / "one"), str(tmp_path / "two")
  # the same 2-device mesh in one process (forced CPU devices) and over two
  # processes (one device each, gloo collectives)
  _run([*TINY, f"--workdir={one}"],
       {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"})
  proc = _run([*TINY, f"--workdir={two}"], launch=2)
  assert "success_rate" in proc.stdout  # process 0's summary is shown
  results = files.read_json(os.path.join(two, "results.json"))
  assert (results["devices"], results["processes"]) == (2, 2)
  assert os.path.exists(os.path.join(two, "logs", "process_1.log"))
  drop = lambda m: {k: v for k, v in m.items()
                    if k not in ("devices", "processes")}
  assert drop(kill_resume.metrics(one)) == drop(kill_resume.metrics(two))
  assert filecmp.cmp(os.path.join(one, "embedding.npy"),
                     os.path.join(two, "embedding.npy"), shallow=False)


# per-frame stand-ins for the VAE's held-out terms [M, 2], cheap to compile
# (the script below jits the same)
def _frame_terms(variables, x):
  del variables
  flat = x.reshape(x.shape[0], -1).astype(jnp.float32)
  return jnp.stack([flat.mean(1), flat.std(1)], axis=-1)


# Two processes read one memory-mapped image dataset, each only its rows:
# the local metric's features, the pair tables' identical-frame labels and
# the VAE baseline's mean frame, held-out losses and latents come out whole
# on every process, equal to one process reading it all.
_READ_BY_PROCESS = r"""
import json, sys
import numpy as np
from p2v_jax import distributed
distributed.initialize(sys.argv[3], int(sys.argv[4]), int(sys.argv[5]))
import jax
import jax.numpy as jnp
from experiments.configs import nav
from p2v_jax import files, mesh, models, neighbors
from p2v_jax.data import pairs
from p2v_jax.data.dataset import TrajectoryDataset
path, out = sys.argv[1], sys.argv[2]
VAE_FRAMES = int(sys.argv[6])
TERMS = jax.jit(lambda variables, x: jnp.stack(
    [x.reshape(x.shape[0], -1).astype(jnp.float32).mean(1),
     x.reshape(x.shape[0], -1).astype(jnp.float32).std(1)], axis=-1))
ds = TrajectoryDataset.load(path, map_frames=True)
assert isinstance(ds.obs, np.memmap)
config = nav.get_config("c_maze_image")
metric, params = models.build_local_metric(config, ds.obs, 0)
query, _ = neighbors.encode_all(metric, params, ds.obs)
tables = pairs.build_pair_tables(ds, np.unique(ds.traj_id), 1, 1.0,
                                 map_rows=mesh.by_process_rows)
read = files.mapped_bytes(path)
# a conv Phi over the frames (plan2vec.input=pixels): one value-iteration
# step on the pipeline's path, then Phi of every node
from p2v_jax import graph as graph_lib, pipeline, plan2vec as p2v_lib
from p2v_jax.metric_writer import MetricWriter
n = len(ds.obs)
rng = np.random.default_rng(1)
graph = graph_lib.from_neighbors(
    rng.integers(0, n, (n, 4)).astype(np.int32),
    rng.uniform(0.5, 1.0, (n, 4)).astype(np.float32), np.ones((n, 4), bool))
config.plan2vec.update(input="pixels", latent=8, steps=1, steps_per_call=1,
                       checkpoint_every=1, uniform_batch=16, rollout_agents=2,
                       rollout_horizon=4)
config.quiet = True
net, phi_params = pipeline.train_plan2vec(
    config, ds.obs, graph, f"{out}_phi", MetricWriter(f"{out}_phi.jsonl"),
    mesh.data_mesh())
phi = p2v_lib.embed_every_node(net, phi_params, ds.obs, mesh.data_mesh())
read_phi = files.mapped_bytes(path)
from p2v_jax.baselines import vae
few = ds.obs[:VAE_FRAMES]  # the VAE's readers, by rows, on fewer frames
held = np.sort(np.random.default_rng(0).choice(VAE_FRAMES, 50, replace=False))
held_terms = vae._evaluate(None, few, held, 16, TERMS)
rank = jax.process_index()
np.savez(f"{out}.{rank}.npz", query=np.asarray(query),
         label=tables.pos_label, mean_image=vae._mean_image(few, held, None),
         held_terms=[held_terms[k] for k in sorted(held_terms)], phi=phi,
         **{f"phi_param_{i}": np.asarray(leaf) for i, leaf in
            enumerate(jax.tree_util.tree_leaves(phi_params))})
with open(f"{out}.{rank}.json", "w") as f:
  json.dump({"rows": mesh.process_row_ranges(len(ds.obs), mesh.data_mesh()),
             "read": read, "read_phi": read_phi}, f)
"""


def _free_port():
  with socket.socket() as s:
    s.bind(("localhost", 0))
    return s.getsockname()[1]


def test_each_process_reads_only_its_rows_of_the_frames(tmp_path):
  from p2v_jax import models, neighbors  # pylint: disable=import-outside-toplevel
  from experiments.configs import nav  # pylint: disable=import-outside-toplevel
  from p2v_jax.data import pairs  # pylint: disable=import-outside-toplevel
  from p2v_jax.data.dataset import TrajectoryDataset  # pylint: disable=import-outside-toplevel
  rng = np.random.default_rng(0)
  # 4 000 frames of 12 KiB (47 MiB; the kernel maps a file's pages in
  # folios of up to 2 MiB, so a half must be large against that): 200
  # trajectories of 20, some steps repeated
  n = 4000
  obs = rng.integers(0, 256, (n, 64, 64, 3), dtype=np.uint8)
  obs[1::7] = obs[0::7][:len(obs[1::7])]
  ds = TrajectoryDataset(
      obs=obs, traj_id=np.repeat(np.arange(200, dtype=np.int32), 20),
      t=np.tile(np.arange(20, dtype=np.int32), 200), meta={})
  path = str(tmp_path / "frames.npz")
  ds.save(path)
  vae_frames = 200
  script = tmp_path / "read.py"
  script.write_text(_READ_BY_PROCESS)
  address = f"localhost:{_free_port()}"
  env = dict(os.environ, PYTHONPATH=REPO)
  procs = [subprocess.Popen(  # pylint: disable=consider-using-with
      [sys.executable, str(script), path, str(tmp_path / "out"), address,
       "2", str(rank), str(vae_frames)],
      cwd=REPO, env=env, stderr=subprocess.PIPE, text=True)
           for rank in range(2)]
  for proc in procs:
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-3000:]
  config = nav.get_config("c_maze_image")
  metric, params = models.build_local_metric(config, obs, 0)
  query, _ = neighbors.encode_all(metric, params, obs)
  labels = pairs.build_pair_tables(ds, np.unique(ds.traj_id), 1, 1.0).pos_label
  assert 0 < labels.tolist().count(0.0) < len(labels)  # both kinds of step
  # the VAE baseline's mean frame and held-out terms, from each process's
  # rows: the bits of one process reading them all
  from p2v_jax.baselines import vae  # pylint: disable=import-outside-toplevel
  few = obs[:vae_frames]
  held = np.sort(np.random.default_rng(0).choice(vae_frames, 50,
                                                 replace=False))
  mean_image = vae._mean_image(few, held, None)  # pylint: disable=protected-access
  held_terms = vae._evaluate(None, few, held, 16, jax.jit(_frame_terms))  # pylint: disable=protected-access
  assert mean_image.shape == (64, 64, 3) and mean_image.dtype == np.float64
  # the conv Phi the processes trained, rebuilt here from its leaves: its
  # embedding of every node, gathered from the processes' rows, is this
  # process's embedding of all frames at once, bit for bit
  from p2v_jax import plan2vec as p2v_lib  # pylint: disable=import-outside-toplevel
  pixels = nav.get_config("c_maze_image")
  pixels.plan2vec.update(input="pixels", latent=8)
  net, init = models.build_embedding(pixels, obs, pixels.seed + 7)
  leaves, treedef = jax.tree_util.tree_flatten(init)
  for rank in range(2):
    with np.load(tmp_path / f"out.{rank}.npz") as got:
      np.testing.assert_array_equal(got["query"], np.asarray(query))
      np.testing.assert_array_equal(got["label"], labels)
      np.testing.assert_array_equal(got["mean_image"], mean_image)
      np.testing.assert_array_equal(
          got["held_terms"], [held_terms[k] for k in sorted(held_terms)])
      trained = [got[f"phi_param_{i}"] for i in range(len(leaves))]
      assert any(np.any(a != b) for a, b in zip(trained, leaves))  # it trained
      phi = p2v_lib.embed_every_node(
          net, jax.tree_util.tree_unflatten(treedef, trained), obs)
      np.testing.assert_array_equal(got["phi"], phi)
    seen = files.read_json(tmp_path / f"out.{rank}.json")
    assert seen["rows"] == [[0, n // 2], [n // 2, n]]
    # its half of the frames, and the pages beyond it that the kernel maps
    # with a fault; never the whole file, a conv Phi's training and
    # embedding of every node included
    assert 0.45 * obs.nbytes <= seen["read"] <= 0.6 * obs.nbytes, seen
    assert seen["read_phi"] <= 0.6 * obs.nbytes, seen
