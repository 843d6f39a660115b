"""A pytest plugin: seconds of XLA backend compile and of each test, per
test, from JAX's monitoring events (only the pytest processes' own
compiles: a test's subprocesses are not seen).

  PYTHONPATH=docs/results/suite_time/compile_share P2V_TEST_CACHE=<empty dir> \
      python -m pytest tests -n 2 --dist loadfile -p compile_prof
  python docs/results/suite_time/compile_share/summary.py OUT_DIR

Each worker writes OUT_DIR/compile_<worker>.json ($P2V_COMPILE_PROF_OUT,
default the current folder).
"""
import collections
import json
import os

import pytest

_current = {"test": "<collection>"}
_compile = collections.Counter()
_duration = collections.Counter()


def _listen(event, seconds, **_):
  if event == "/jax/core/compile/backend_compile_duration":
    _compile[_current["test"]] += seconds


def pytest_configure(config):
  del config
  from jax import monitoring  # pylint: disable=import-outside-toplevel
  monitoring.register_event_duration_secs_listener(_listen)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
  del nextitem
  _current["test"] = item.nodeid
  yield


def pytest_runtest_logreport(report):
  _duration[report.nodeid] += report.duration


def pytest_sessionfinish(session):
  del session
  out = os.environ.get("P2V_COMPILE_PROF_OUT", ".")
  worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
  with open(os.path.join(out, f"compile_{worker}.json"), "w") as f:
    json.dump({"compile": _compile, "duration": _duration}, f, indent=0)
