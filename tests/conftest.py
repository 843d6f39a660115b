"""Shared test setup: strict rank promotion, a persistent compile cache, and
a fixture that records which functions JAX compiles."""

import contextlib
import logging
import os

import jax
import pytest

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Implicit rank promotion hides shape bugs; make it an error in every test.
jax.config.update("jax_numpy_rank_promotion", "raise")

# Compiled executables are reused across test runs (the folder is ignored by
# git); a cache hit still goes through tracing, so compile counting below is
# unaffected.
jax.config.update("jax_compilation_cache_dir",
                  os.path.join(REPO_ROOT, ".jax_cache"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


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
