"""How long one process may wait at `distributed.barrier` for another (gloo
on CPU). Start it twice, rank 0 and 1, with the same free port:

  python barrier_wait.py localhost:PORT RANK SECONDS [--first]

Rank 0 sleeps SECONDS, then both meet at a barrier. Without --first an
earlier barrier has already run (the gloo context exists); with it the
late barrier is the first collective.
"""
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                "..", "..", "..", ".."))

from p2v_jax import distributed

distributed.initialize(sys.argv[1], 2, int(sys.argv[2]))
import jax

if "--first" not in sys.argv:
  distributed.barrier("first")
start = time.time()
if jax.process_index() == 0:
  time.sleep(float(sys.argv[3]))
distributed.barrier("slow")
print(jax.process_index(), "passed after", round(time.time() - start, 1),
      flush=True)
