"""The numeric results.json entries two runs differ in, timings aside.

  python compare_results.py A/results.json B/results.json
"""
import json
import sys

SKIP = ("timings", "seconds", "peak_rss", "compile", "wall", "_s")


def flat(tree, prefix=""):
  out = {}
  for key, value in tree.items():
    if isinstance(value, dict):
      out.update(flat(value, prefix + key + "."))
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
      out[prefix + key] = value
  return out


def main(path_a, path_b):
  with open(path_a) as f:
    a = flat(json.load(f))
  with open(path_b) as f:
    b = flat(json.load(f))
  shared = [k for k in a if k in b and not any(s in k for s in SKIP)]
  differ = {k: (a[k], b[k]) for k in shared if a[k] != b[k]}
  print(f"numeric keys compared {len(shared)}, differ: "
        f"{json.dumps(differ, indent=0)}")


if __name__ == "__main__":
  main(sys.argv[1], sys.argv[2])
