"""The scaling curves' figure: time and peak memory per stage against N,
and time against the device count (p2v_jax/paper/scaling.py)."""

from __future__ import annotations

from typing import Any

from p2v_jax.paper import scaling
from p2v_jax.plots import canvas


def plot_scaling(path: str, report: dict[str, Any]) -> str:
  """Three panels from experiments.scaling's report: seconds against N
  (log-log, fitted exponent in the legend), peak RSS against N, seconds
  against devices at one N."""
  fig = canvas.new_figure(figsize=(13, 4.2))
  time_ax, mem_ax, dev_ax = fig.subplots(1, 3)
  fits = report.get("fits", {})
  for stage in scaling.STAGES:
    pts = [(p["n"], p["stages"][stage]) for p in report["by_n"]
           if "seconds" in p["stages"].get(stage, {})]
    if not pts:
      continue
    ns = [n for n, _ in pts]
    label = stage
    if stage in fits:
      label += f" (N^{fits[stage]['exponent']:.2f})"
    time_ax.plot(ns, [r["seconds"] for _, r in pts], "o-", label=label)
    mem_ax.plot(ns, [r["peak_rss_mib"] for _, r in pts], "o-", label=stage)
  for ax, ylabel in ((time_ax, "seconds (per step / per query)"),
                     (mem_ax, "peak RSS of the process (MiB)")):
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("frames N")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
  time_ax.legend(fontsize=7)
  time_ax.set_title("time against N (1 device)")
  mem_ax.set_title("peak memory against N")
  by_devices = report.get("by_devices", [])
  for stage in ("neighbor_search", "plan2vec_step"):
    pts = [(p["devices"], p["stages"][stage]["seconds"]) for p in by_devices
           if "seconds" in p["stages"].get(stage, {})]
    if pts:
      dev_ax.plot([d for d, _ in pts], [s for _, s in pts], "o-",
                  label=stage)
  dev_ax.set_xlabel("devices in the data mesh (forced CPU devices)")
  dev_ax.set_ylabel("seconds")
  dev_ax.set_title(f"time against devices, N = {report.get('device_n')}"
                   "\n(forced devices share 2 cores)")
  dev_ax.grid(True, alpha=0.3)
  if by_devices:
    dev_ax.legend(fontsize=7)
  return canvas.save(fig, path)
