"""Shared test setup: strict rank promotion, a persistent compile cache, and
a fixture that records which functions JAX compiles."""

import contextlib
import logging
import os

import jax
import pytest

from p2v_jax import files

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Implicit rank promotion hides shape bugs; make it an error in every test.
jax.config.update("jax_numpy_rank_promotion", "raise")

# Compiled executables are reused across test runs (the folder is ignored by
# git), in this process, in the pipeline runs (which turn the cache on
# themselves) and in the binaries the tests start (they inherit the
# variable); a cache hit still goes through tracing, so compile counting
# below is unaffected.
# P2V_TEST_CACHE=<empty folder> times the suite as a clean clone runs it.
os.environ[files.COMPILE_CACHE_ENV] = (os.environ.get("P2V_TEST_CACHE")
                                       or os.path.join(REPO_ROOT, ".jax_cache"))
files.enable_compile_cache()


class _CompileRecorder(logging.Handler):
  """Collects the names in JAX's 'Compiling <name> with ...' log lines."""

  def __init__(self):
    super().__init__(level=logging.DEBUG)
    self.names = []

  def emit(self, record):
    message = record.getMessage()
    if message.startswith("Compiling "):
      self.names.append(message[len("Compiling "):].split(" with ")[0])


@pytest.fixture
def compile_log():
  """`with compile_log() as names:` lists every computation compiled inside.

  Names look like 'jit(chunk)'. Tracing-cache hits compile nothing and add
  no name; persistent-cache hits are still listed (they are re-lowered).
  """

  @contextlib.contextmanager
  def capture():
    recorder = _CompileRecorder()
    logger = logging.getLogger("jax")
    logger.addHandler(recorder)
    try:
      with jax.log_compiles(True):
        yield recorder.names
    finally:
      logger.removeHandler(recorder)

  return capture


def pytest_collection_modifyitems(items):
  """Files with end-to-end (`slow`) tests first, each file's tests in their
  own order: with `--dist loadfile` the workers take files in this order,
  so the long files start early and the short ones fill the end instead
  of one worker finishing a long file alone."""
  heavy = {item.path for item in items if item.get_closest_marker("slow")}
  items.sort(key=lambda item: item.path not in heavy)  # a stable sort
