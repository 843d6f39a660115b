"""graph.to_csr and graph_search.Csr.from_graph on a finished c_maze_state
run's graph (10 000 nodes, 1.1 M edges), against the three-key np.lexsort
they used before (kept here for the comparison), in one process:
  python csr_build.py WORKDIR"""
import sys, time
import numpy as np
import scipy.sparse
from p2v_jax import graph as graph_lib, graph_search


def lexsort_csr(graph, data):
  src, dst, _ = graph_lib.edge_list(graph)
  order = np.lexsort((data, dst, src))
  src, dst, data = src[order], dst[order], data[order]
  first = np.ones(len(src), bool)
  first[1:] = (src[1:] != src[:-1]) | (dst[1:] != dst[:-1])
  n = graph.num_nodes
  return scipy.sparse.csr_matrix((data[first], (src[first], dst[first])),
                                 shape=(n, n))


g = np.load(sys.argv[1] + "/graph.npz")
graph = graph_lib.from_neighbors(g["idx"], g["score"], g["valid"], 0.05, 0.0)
cost = graph_lib.edge_list(graph)[2].astype(np.float64)
times = {"to_csr": [], "Csr.from_graph": [], "lexsort (before)": []}
for _ in range(5):
  for name, fn in (("to_csr", lambda: graph_lib.to_csr(graph, "cost")),
                   ("Csr.from_graph", lambda: graph_search.Csr.from_graph(graph)),
                   ("lexsort (before)", lambda: lexsort_csr(graph, cost))):
    t = time.perf_counter(); out = fn(); times[name].append(time.perf_counter() - t)
new, old = graph_lib.to_csr(graph, "cost"), lexsort_csr(graph, cost)
same = all(np.array_equal(getattr(new, a), getattr(old, a)) for a in ("indptr", "indices", "data"))
for name, ts in times.items():
  print(f"{name}: median {np.median(ts):.3f} s over 5 (interleaved)")
print(f"edges {new.nnz}; to_csr identical to the lexsort build: {same}")
