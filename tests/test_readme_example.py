"""README.md's "Using the pieces" example runs and plans.

The first ```python block after the "## Using the pieces" heading is
executed as a script in a fresh interpreter. It prints the greedy success
rate on a trained and on an untrained Phi; trained Plan2Vec must clear a
bar that the untrained Phi (about 0.07-0.10 on these 600 frames) is far
below, so the test fails if the composed pieces stop learning.
"""

import os
import re
import subprocess
import sys

import pytest

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HEADING = "## Using the pieces"
# measured with 1 000 metric / 600 value-iteration steps: 0.885 (seeds
# 1, 2 of the data: 0.980, 0.935); 2 000 / 1 200: 0.915 (0.910, 0.955)
BAR = 0.7
MARGIN = 0.5  # over the untrained Phi (measured 0.075)


def readme_example() -> str:
  with open(os.path.join(REPO_ROOT, "README.md"), encoding="utf-8") as f:
    text = f.read()
  assert HEADING in text, f"README.md has no {HEADING!r} section"
  after = text[text.index(HEADING):]
  match = re.search(r"^```python\n(.*?)^```", after, re.DOTALL | re.MULTILINE)
  assert match, f"no ```python block after {HEADING!r} in README.md"
  return match.group(1)


@pytest.mark.slow
def test_readme_example_runs_and_plans(tmp_path):
  script = tmp_path / "readme_example.py"
  script.write_text(readme_example())
  # the tests' persistent compile cache in the child too (as
  # tests/test_benchmark.py): a warm rerun skips the example's compiles
  env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"),
             JAX_COMPILATION_CACHE_DIR=os.path.join(REPO_ROOT, ".jax_cache"),
             JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
             JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0")
  proc = subprocess.run([sys.executable, str(script)], cwd=REPO_ROOT,
                        env=env, capture_output=True, text=True,
                        timeout=600, check=False)
  assert proc.returncode == 0, proc.stderr[-3000:]
  rates = dict(re.findall(r"^(\w+) success_rate ([0-9.]+)$", proc.stdout,
                          re.MULTILINE))
  assert set(rates) == {"untrained", "plan2vec"}, proc.stdout
  trained, untrained = float(rates["plan2vec"]), float(rates["untrained"])
  assert trained >= BAR, proc.stdout
  assert trained >= untrained + MARGIN, proc.stdout
