"""Per test file: seconds (setup + call + teardown) and seconds of XLA
backend compile inside the pytest workers, from compile_prof.py's files.

  python docs/results/suite_time/compile_share/summary.py DIR   # DIR/compile_gw*.json
"""
import collections
import glob
import json
import os
import sys


def main(folder):
  seconds, compile_s = collections.Counter(), collections.Counter()
  for path in sorted(glob.glob(os.path.join(folder, "compile_gw*.json"))):
    with open(path) as f:
      data = json.load(f)
    for test, s in data["duration"].items():
      seconds[test.split("::")[0]] += s
    for test, s in data["compile"].items():
      compile_s[test.split("::")[0]] += s
  print("| file | seconds | of them XLA compile in the worker |")
  print("|---|---|---|")
  for name, s in seconds.most_common():
    print(f"| {name} | {s:.1f} | {compile_s[name]:.1f} |")
  print(f"| (all, summed over the workers) | {sum(seconds.values()):.1f} | "
        f"{sum(compile_s.values()):.1f} |")


if __name__ == "__main__":
  main(sys.argv[1])
