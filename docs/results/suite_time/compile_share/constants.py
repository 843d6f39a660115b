"""Whether a Plan2Vec chunk's lowered program changes with the data's
normalisation statistics or with the seed (both closed over, so HLO
constants): `python docs/results/suite_time/compile_share/constants.py`."""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from opt_level import lowered_chunk  # the folder, put on the path above


def main():
  a = np.random.default_rng(1).uniform(size=(200, 2)).astype(np.float32)
  base = lowered_chunk(a, seed=0).as_text()
  other_data = lowered_chunk(a * 3.0 + 1.0, seed=0).as_text()
  other_seed = lowered_chunk(a, seed=1).as_text()
  print("data changes HLO:", base != other_data,
        " seed changes HLO:", base != other_seed)


if __name__ == "__main__":
  main()
