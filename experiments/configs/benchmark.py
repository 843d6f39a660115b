"""Benchmark configs: `get_config("")` (the full one) or `get_config("smoke")`.

  --config=experiments/configs/benchmark.py
  --config=experiments/configs/benchmark.py:smoke --config.n=500
  --config=experiments/configs/benchmark.py --config.only=graph_build \
      --config.graph_n=100000
  --config=experiments/configs/benchmark.py --config.only=knn_embedding \
      --config.knn_n=1000000 --config.knn_queries=100000

`only` names entries to run alone, without the dataset of the others:
matmul_f32, graph_build, knn_embedding, planning_cost (comma-separated, in
that order of the list given). p2v_jax/paper/timing_suite.py reads this
config.
"""

import ml_collections


def get_config(arg: str = "") -> ml_collections.ConfigDict:
  if arg not in ("", "smoke"):
    raise ValueError(f"config arg must be '' or 'smoke', got {arg!r}")
  smoke = arg == "smoke"

  c = ml_collections.ConfigDict()
  c.only = ""  # e.g. "graph_build,matmul_f32": just these entries
  c.n = 10000  # state points: n // 10 rollouts of 10 frames
  c.layout = "c_maze"
  c.repeats = 3  # steady-state calls per timed piece
  c.seed = 0  # data, networks and query pairs
  c.image = True  # also render n frames and time the image networks
  c.image_config = "c_maze_image"  # nav config of the image networks
  c.pipeline = True  # also time one whole pipeline run
  c.pipeline_config = "c_maze_state"  # nav config of that run

  c.matmul_size = 2048  # the f32 ceiling: [size, size] x [size, size]
  c.matmul_min_repeats = 5  # cheap calls, and every fraction's denominator

  c.lm_batch = 256  # local-metric train batch (pairs)
  c.lm_steps_per_call = 100  # train steps per jitted chunk
  c.lm_train_steps = 3000  # untimed, before the search: a real-run graph
  c.num_neighbors = 128  # K of the search and of graph_build
  c.radius = 1.0  # score radius of the search and of graph_build
  c.allpairs_repeats = 1  # steady calls of the all-pairs search
  # the same network's all-pairs scoring in PyTorch, in the same run, when
  # torch is installed (the torch-peer extra): best of 1 / 2 threads
  c.torch_peer = True
  c.torch_chunk_size = 128

  c.p2v_latent = 64  # Phi's embedding size
  # the Plan2Vec chunk's batch: uniform pairs + agents x horizon rollouts
  c.p2v_uniform_batch = 256
  c.p2v_rollout_agents = 32
  c.p2v_rollout_horizon = 8
  c.p2v_steps_per_call = 5
  c.greedy_queries = 500  # (start, goal) pairs of the batched greedy walk
  c.greedy_horizon = 50  # its steps
  c.dijkstra_sources = 10  # single-source scipy Dijkstra calls per repeat

  c.image_lm_batch = 128  # pairs
  # XLA-CPU convolutions inside a while loop are ~30x slower: the image
  # chunk is unrolled and kept short.
  c.image_lm_steps_per_call = 10
  c.image_lm_train_steps = 300  # untimed, before the image search

  c.graph_n = 0  # nodes of graph_build (0: n)
  c.graph_candidates = 64  # the planning-cost sweep's candidates per node

  # knn_embedding (p2v_jax/paper/knn_timings.py): the exact kNN of knn_n
  # Gaussian-mixture points against faiss-cpu (the `bench` extra; null
  # faiss fields without it). knn_queries > 0: that many query rows drawn
  # at random (all knn_n rows stay keys); 0: every row.
  c.knn_n = 100_000
  c.knn_dim = 64
  c.knn_k = 32
  c.knn_queries = 0
  c.knn_clusters = 1000  # mixture components
  c.knn_chunk = 1024  # query rows per jitted call (p2v_jax.knn.all_knn)
  c.knn_block = 2048  # keys per matrix product
  c.knn_segment = 64  # blocks per running top-k merge of group minima
  c.knn_group = 16  # keys per group of the first stage
  c.knn_slack = 8  # groups re-ranked beyond k + 1 (float near-ties)
  c.knn_hnsw_m = 32  # faiss IndexHNSWFlat(d, M)
  c.knn_hnsw_ef_construction = 40  # faiss's default
  c.knn_hnsw_ef_search = 64  # >= k + 1; recall ~0.996 at 100 000 points

  # planning_cost (only when named in `only`): planning_cost.measure on a
  # graph of cost_rollouts x 10 frames, with the local metric and Phi of a
  # finished run of cost_config (trained first if cost_run_dir has none).
  c.cost_config = "open_room_state"
  c.cost_run_dir = ""  # "": train into a temporary folder
  c.cost_rollouts = 10000
  c.cost_queries = 20
  c.cost_timing_queries = 1000
  c.cost_candidates = 64
  c.cost_edges = "unit,score"

  if smoke:
    c.n = 1000
    c.repeats = 1
    c.lm_train_steps = 300
    c.dijkstra_sources = 5
    c.image_lm_train_steps = 0
    c.pipeline_config = "c_maze_state,smoke"
    c.cost_config = "open_room_state,smoke"
    c.cost_rollouts = 30
    c.cost_queries = 5
    c.cost_timing_queries = 20
    c.knn_n = 2000
  return c
