"""Multi-process runs (p2v_jax/distributed.py, experiments.launch) and
damaged checkpoints (p2v_jax/checkpoint.py)."""

import filecmp
import os
import subprocess
import sys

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
