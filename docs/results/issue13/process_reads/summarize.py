"""Run A (one process, 2 devices) against run B (2 processes) of
measure.sh, and the frames B's processes read:
`python docs/results/issue13/process_reads/summarize.py OUT`."""
import filecmp
import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                "..", "..", "..", ".."))

from p2v_jax import files
from p2v_jax.paper import kill_resume


def main(out):
  one, two = os.path.join(out, "one"), os.path.join(out, "two")
  a, b = kill_resume.metrics(one), kill_resume.metrics(two)
  expected = ("processes", "frames_read")  # what a 2-process run adds
  differ = {k: (a.get(k), b.get(k)) for k in sorted(set(a) | set(b))
            if a.get(k) != b.get(k) and k not in expected}
  same_files = {name: filecmp.cmp(os.path.join(one, name),
                                  os.path.join(two, name), shallow=False)
                for name in ("embedding.npy", "graph.npz", "vae_embedding.npy")
                if os.path.exists(os.path.join(one, name))}
  if os.path.exists(os.path.join(one, "vae.json")):  # the VAE baseline ran
    vae_one, vae_two = (files.read_json(os.path.join(d, "vae.json"))
                        for d in (one, two))
    same_files["vae.json heldout, heldout_at_init"] = all(
        vae_one[k] == vae_two[k] for k in ("heldout", "heldout_at_init"))
  results = files.read_json(os.path.join(two, "results.json"))
  read = results["frames_read"]
  total = read["frames_bytes"]
  lines = [(f"frames: {total} bytes ({total / 2**20:.1f} MiB); "
           f"devices {results['devices']}, processes {results['processes']}"),
           "| after stage | " + " | ".join(
               f"process {p} read (MiB, share)"
               for p in range(len(read["bytes_by_process"]))) + " |",
           "|---|" + "---|" * len(read["bytes_by_process"])]
  for s, stage in enumerate(read["after_stage"]):
    cells = [f"{row[s] / 2**20:.1f} ({row[s] / total:.3f})"
             for row in read["bytes_by_process"]]
    lines.append(f"| {stage} | " + " | ".join(cells) + " |")
  summary = {"metrics_that_differ": differ,
             "metrics_compared": len(set(a) | set(b)) - len(expected),
             "identical_files": same_files,
             "success_rate": results["success_rate"],
             "heldout_success_rate": results.get("heldout_success_rate"),
             "baselines": results.get("baselines"),
             "timings_one": files.read_json(os.path.join(
                 one, "results.json"))["timings_s"],
             "timings_two": results["timings_s"]}
  print("\n".join(lines))
  print(json.dumps(summary, indent=1, sort_keys=True))


if __name__ == "__main__":
  main(sys.argv[1])
