"""JSONL metrics (one line per logged step) and progress lines on stderr."""

from __future__ import annotations

import json
import math
import os
import sys
import time
from typing import Any, ClassVar, Self

import jax
import numpy as np

from p2v_jax import files


def _to_python(value: Any) -> Any:
  value = np.asarray(jax.device_get(value))
  if value.ndim == 0:
    return value.item()
  return value.tolist()


class MetricWriter:
  """Appends `{"stage", "step", ...}` lines to `workdir/metrics.jsonl`.

  A non-finite value of a key containing 'loss' raises FloatingPointError:
  a NaN loss is an error, not a curve.
  """

  def __init__(self, path: str | os.PathLike, enabled: bool = True):
    self.path = os.fspath(path)
    self.enabled = enabled and jax.process_index() == 0

  def write(self, stage: str, step: int, **scalars: Any) -> dict[str, Any]:
    row = {"stage": stage, "step": int(step)}
    row.update({k: _to_python(v) for k, v in scalars.items()})
    for key, value in row.items():
      if "loss" in key and isinstance(value, float) and not math.isfinite(
          value):
        raise FloatingPointError(
            f"{stage} step {step}: {key} is {value}; stopping")
    if self.enabled:
      with open(self.path, "a") as f:
        f.write(json.dumps(row) + "\n")
    return row

  def truncate(self, stage: str, after_step: int) -> None:
    """Drops `stage` rows past `after_step` (used when a run resumes)."""
    if not (self.enabled and os.path.exists(self.path)):
      return
    kept = []
    with open(self.path) as f:
      for line in f:
        try:
          row = json.loads(line)
        except json.JSONDecodeError:
          continue  # a line cut by a kill
        if row.get("stage") == stage and row.get("step", 0) > after_step:
          continue
        kept.append(json.dumps(row) + "\n")
    files.write_text(self.path, "".join(kept))


class Progress:
  """Prints `stage: step/total (rate/s, eta) key=value` lines to stderr."""

  def __init__(self, stage: str, total: int, quiet: bool = False):
    self.stage, self.total, self.quiet = stage, total, quiet
    self.start = time.perf_counter()
    self.first_step = None

  def update(self, step: int, **info: Any) -> None:
    if self.quiet or jax.process_index() != 0:
      return
    if self.first_step is None:
      self.first_step, self.start = step, time.perf_counter()
    elapsed = time.perf_counter() - self.start
    done = step - self.first_step
    rate = done / elapsed if elapsed > 0 and done > 0 else float("nan")
    eta = (self.total - step) / rate if rate > 0 else 0.0
    extra = " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                     for k, v in info.items())
    print(f"[{self.stage}] {step}/{self.total} ({rate:.1f}/s, eta {eta:.0f}s)"
          f" {extra}", file=sys.stderr, flush=True)


class CompileStats:
  """Counts and times JAX compiles while active (a context manager).

  `backend_compile_s` is XLA's compile time, which a hit in the persistent
  compilation cache replaces by the time to read the cached executable;
  `trace_s` is tracing plus lowering to MLIR, which every first call in a
  process pays, cache or not. `cache_hits` counts persistent-cache hits.
  """

  _EVENTS: ClassVar[dict[str, str]] = {
      "/jax/core/compile/backend_compile_duration": "backend_compile_s",
      "/jax/core/compile/jaxpr_trace_duration": "trace_s",
      "/jax/core/compile/jaxpr_to_mlir_module_duration": "trace_s"}

  def __init__(self):
    self.backend_compile_s = 0.0
    self.trace_s = 0.0
    self.compiles = 0
    self.cache_hits = 0

  def _on_duration(self, event: str, duration: float, **_: Any) -> None:
    field = self._EVENTS.get(event)
    if field is not None:
      setattr(self, field, getattr(self, field) + duration)
      if field == "backend_compile_s":
        self.compiles += 1

  def _on_event(self, event: str, **_: Any) -> None:
    if event == "/jax/compilation_cache/cache_hits":
      self.cache_hits += 1

  def __enter__(self) -> Self:
    jax.monitoring.register_event_duration_secs_listener(self._on_duration)
    jax.monitoring.register_event_listener(self._on_event)
    return self

  def __exit__(self, *exc: object) -> None:
    jax.monitoring.unregister_event_duration_listener(self._on_duration)
    jax.monitoring.unregister_event_listener(self._on_event)

  def summary(self) -> dict[str, float | int]:
    return {"backend_compile_s": round(self.backend_compile_s, 3),
            "trace_s": round(self.trace_s, 3), "compiles": self.compiles,
            "cache_hits": self.cache_hits}
