"""Seconds per test file from a pytest `--durations=0` listing (setup, call
and teardown added), largest first.

  python docs/results/suite_time/per_file.py docs/results/suite_time/cold_durations.txt
"""
import collections
import re
import sys


def main(path):
  per_file = collections.Counter()
  with open(path) as f:
    for line in f:
      m = re.match(r"\s*([\d.]+)s (?:call|setup|teardown)\s+(tests/[^:]+)::",
                   line)
      if m:
        per_file[m.group(2)] += float(m.group(1))
  print("| file | seconds |")
  print("|---|---|")
  for name, seconds in per_file.most_common():
    print(f"| {name} | {seconds:.1f} |")
  print(f"| (all files, summed over both workers) | "
        f"{sum(per_file.values()):.1f} |")


if __name__ == "__main__":
  main(sys.argv[1])
