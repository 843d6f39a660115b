"""Navigation configs: `get_config("<layout>_<obs>[,smoke]")`.

  --config=experiments/configs/nav.py:c_maze_state
  --config=experiments/configs/nav.py:open_room_state,smoke

`layout` is a shipped layout name (open_room, table, c_maze) or a path to
a layout JSON file (then override it: --config.layout=path/to/file.json).
"""

import ml_collections


def get_config(arg: str = "c_maze_state") -> ml_collections.ConfigDict:
  parts = arg.split(",")
  name, smoke = parts[0], "smoke" in parts[1:]
  unknown = [p for p in parts[1:] if p != "smoke"]
  if unknown or "_" not in name:
    raise ValueError(f"config arg must be '<layout>_<obs>[,smoke]', got "
                     f"{arg!r}")
  layout, obs = name.rsplit("_", 1)
  if obs not in ("state", "image"):
    raise ValueError(f"obs must be 'state' or 'image', got {obs!r}")
  image = obs == "image"

  c = ml_collections.ConfigDict()
  c.seed = 0
  c.family = "navigation"  # navigation, rope or streetlearn
  c.layout = layout
  c.obs = obs
  c.data_path = ""  # an existing dataset .npz instead of generating one
  c.quiet = False
  c.figures = True
  # JAX's persistent compilation cache: a folder, "off", or "" for
  # $P2V_COMPILE_CACHE or else <user cache dir>/p2v_jax/jax_cache
  c.compile_cache = ""
  # devices in the 1-D data mesh the local metric, the neighbour search and
  # Plan2Vec run on (0: all; p2v_jax/mesh.py); results.json records it
  c.devices = 0
  # > 0: the local metric's and Plan2Vec's gradients (and Plan2Vec's
  # target refresh) in this many fixed slices of each batch, added in one
  # order: the same bits on every mesh whose size divides it (0: the
  # compiler's data parallelism, whose bits depend on the mesh size)
  c.mesh_groups = 0

  c.data = ml_collections.ConfigDict()
  c.data.n_rollouts = 1000
  c.data.rollout_len = 10
  c.data.seed = -1  # -1: use `seed`

  c.local_metric = ml_collections.ConfigDict()
  c.local_metric.loss = "smooth_l1"  # or "l2", "nce", "infonce"
  c.local_metric.max_k = 1
  c.local_metric.embed = 64
  c.local_metric.hidden = (64, 64, 64)
  c.local_metric.learning_rate = 1e-3
  c.local_metric.batch_size = 256
  c.local_metric.steps = 4000
  c.local_metric.steps_per_call = 200
  c.local_metric.checkpoint_every = 1000
  c.local_metric.holdout_fraction = 0.1
  c.local_metric.eval_pairs_per_class = 1000
  # image input (ignored for states)
  c.local_metric.arch = "siamese"  # or "stacked" (channel-stacked frames)
  c.local_metric.conv_block = 8  # space-to-depth block of the first layer
  c.local_metric.conv_channels = (32, 64)
  c.local_metric.conv_dense = 128
  c.local_metric.conv_latent = 32

  c.graph = ml_collections.ConfigDict()
  c.graph.radius = 1.0  # keep edges with min_score <= f(x, x') <= radius
  c.graph.min_score = -1e9  # e.g. 0.8 with radius 1.2: the band N(1, 0.2)
  c.graph.num_neighbors = 128
  c.graph.min_cost = 0.05
  c.graph.cost_offset = 0.0  # added to every edge's cost (a per-hop charge)
  c.graph.min_neighbors = 8  # top up rows with fewer edges than this ...
  c.graph.fallback_radius = 1.5  # ... from candidates scoring at most this
  c.graph.symmetrize = True  # add j->i for every i->j (motion is reversible)
  c.graph.chunk_size = 128
  c.graph.key_block = 256
  # "all_pairs" (the paper's batched search, O(N^2)) or "candidates" (the
  # num_candidates nearest observations, reranked by the local metric:
  # O(N M), for 10^5 frames and more)
  c.graph.search = "all_pairs"
  c.graph.num_candidates = 256

  c.plan2vec = ml_collections.ConfigDict()
  # images: an MLP head over the siamese metric's frozen conv encoder, or
  # "pixels": a conv Phi of its own trained end to end by value iteration
  # (then refresh_every > 1: each refresh runs it over every frame)
  c.plan2vec.input = "local_metric_features"
  c.plan2vec.latent = 64  # measured: RESULTS.md, latent sweep
  c.plan2vec.hidden = (128, 128)
  c.plan2vec.fourier_octaves = 3  # input features sin/cos(2^k pi x), k < 3
  c.plan2vec.learning_rate = 3e-3
  c.plan2vec.lr_schedule = "cosine"  # or "constant"
  c.plan2vec.steps = 2000
  c.plan2vec.steps_per_call = 50
  c.plan2vec.refresh_every = 1  # target embeddings re-cached every step
  c.plan2vec.checkpoint_every = 500
  c.plan2vec.uniform_batch = 256
  c.plan2vec.rollout_agents = 32
  c.plan2vec.rollout_horizon = 8
  c.plan2vec.epsilon = 0.2
  c.plan2vec.her_fraction = 0.5
  c.plan2vec.target_tau = 1.0
  c.plan2vec.huber_delta = 1.0
  # the cost-to-go's head and what fits it (p2v_jax/heads.py, objectives.py)
  c.plan2vec.head = "l2"  # l2 | l1 | mrn | iqe | bilinear
  c.plan2vec.iqe_component = 8  # iqe: coordinates per component
  c.plan2vec.objective = "value_iteration"  # | expectile | distillation | qrl
  c.plan2vec.expectile_tau = 0.7  # expectile: HILP's tau
  c.plan2vec.distill_sources = 256  # distillation: Dijkstra sources
  c.plan2vec.qrl_cap = 0.0  # qrl: 0 = 1.5 x the graph's largest path cost
  c.plan2vec.qrl_penalty = 100.0  # qrl: weight of the one-step constraint

  c.eval = ml_collections.ConfigDict()
  c.eval.episodes = 500
  c.eval.horizon = 50
  c.eval.success_radius = 0.04
  c.eval.success_rule = "radius"  # or "step_quantile", "node_spacing"
  c.eval.success_quantile = 0.9  # step_quantile: of consecutive frames
  c.eval.success_spacings = 1.0  # node_spacing: in meta["node_spacing"]
  c.eval.max_goal_steps = 0  # > 0: goals within this many true steps
  c.eval.seed = 2024
  # the planner scored as `success_rate` (p2v_jax/planners.py), and those
  # scored beside it under results.json's `planners`
  c.eval.planner = "greedy"  # greedy | lookahead | astar | subgoal
  c.eval.planners = ()
  c.eval.lookahead = 2  # lookahead: hops searched per step
  c.eval.baselines = ("sptm_1step", "sptm_full", "vae", "random", "oracle")
  c.eval.vae_latent = 2  # the paper's VAE baseline
  c.eval.vae_steps = 0  # 0: vae.default_steps (images 1200, states 3000)
  c.eval.true_path_radius = 0.045  # GT radius graph for rank correlation
  c.eval.rank_sources = 50
  c.eval.cost_queries = 20  # test pairs searched with counted Dijkstra / A*
  c.eval.heldout = image  # clean-v1-heldout on fresh rollouts
  c.eval.heldout_rollouts = 100
  c.eval.heldout_seed = 777

  # closed-loop-v1 (p2v_jax/eval/closed_loop.py): the agent executes its
  # plans in the env, from starts and to goals that are not dataset frames
  # (images: the agent sees rendered frames' conv features; 0 episodes:
  # off). Agent and controller settings are the OGBench agent's, the
  # controller's offsets cut to the 10-frame rollouts.
  c.eval.closed_loop_episodes = 200
  c.eval.closed_loop_steps = 200  # env steps (c_maze episodes: 59 on average)
  c.eval.closed_loop_seed = 4040
  c.controller = ml_collections.ConfigDict()
  c.controller.hidden = (256, 256)
  c.controller.max_offset = 3  # target frames 1..3 ahead in training
  c.controller.steps = 3000
  c.controller.batch_size = 512
  c.controller.learning_rate = 1e-3
  c.agent = ml_collections.ConfigDict()
  c.agent.prefilter = 128
  # hops to the waypoint, chosen on validation episodes (closed_loop_seed
  # 999, never 4040): on 10 000-frame graphs a hop is a fraction of an env
  # step, so 2 hops put the waypoint on the agent (RESULTS.md)
  c.agent.lookahead = 8
  c.agent.margin = 0.5
  c.agent.commit_to_goal = True
  c.agent.hold_steps = 10
  c.agent.reach_score = 0.5
  # the waypoint: the furthest of `lookahead` hops the metric scores within
  # this (0: always the lookahead-th hop)
  c.agent.waypoint_score = 0.0
  # stalled this many steps: stop trusting the node and the edges toward
  # the waypoint, replan (agent.EpisodePlans; 0: never)
  c.agent.prune_after = 0
  # "plan": follow least-cost paths on the learned graph; "greedy": every
  # hop by agent.planner on Phi (practice episodes always plan)
  c.agent.mode = "plan"
  # the hop off the plan (greedy mode): greedy | lookahead | subgoal
  # (p2v_jax/planners.py), lookahead's depth in hops
  c.agent.planner = "greedy"
  c.agent.planner_depth = 2
  # practice episodes before the evaluation (0: none): each drops the edges
  # it gets stuck on for `practice_prune_after` steps, and the evaluated
  # agent plans on the graph without the union of them (closed_loop.practice)
  # 200 practice episodes, with the stall breaker (validation seed 999,
  # seed-0 trainings): c_maze 0.62 -> 0.88 (breaker) -> 0.97 (both); table
  # 0.96 -> 1.00 (breaker) / 0.99 (both); RESULTS.md
  c.agent.practice_episodes = 200
  # a step that left the observation unchanged: take the next nearest
  # discrete action (closed_loop.StallBreaker)
  c.agent.break_stalls = True
  # ... and every return to an observation seen before in the episode
  c.agent.break_cycles = False
  c.agent.practice_prune_after = 20
  c.agent.practice_seed_offset = 1  # starts / goals: closed_loop_seed + this
  # localisation hysteresis: stay on the last node while the metric scores
  # it within this of the closest (agent.localise_nodes; 0: off)
  c.agent.stay_margin = 0.0

  if image:
    c.local_metric.batch_size = 128
    c.local_metric.steps = 2000
    c.local_metric.steps_per_call = 10  # unrolled (see local_metric.py)
    c.plan2vec.fourier_octaves = 0
    # Let every edge with f <= radius in: with K = 128 the siamese graph
    # was capped on ~46 % of nodes and BFS beat any greedy walk by 9-12 %
    # in hops (even greedy on true distance); K = 256 measured 1.077.
    c.graph.num_neighbors = 256
    # One unit per hop (every edge has f <= radius = 1): clean-v1 counts
    # hops, and on the image graphs the score-as-cost Phi tracked straight
    # -line distance, which greedy follows 10-12 % longer than BFS.
    c.graph.min_cost = 1.0
    c.plan2vec.steps = 6000
    c.plan2vec.checkpoint_every = 1000
    # closed loop from frames, chosen on validation episodes (seed 999,
    # open_room seed 0; RESULTS.md): an image graph's hop is several env
    # steps (mean degree ~100), so the waypoint is 2 hops out, renewed
    # every step; 1 / 2 / 3 / 4 / 8 hops scored 0.26 / 0.93 / 0.89 / 0.65 /
    # 0.29 with the hold, 2 hops without it 0.95 (0.96 without the margin)
    c.agent.lookahead = 2
    c.agent.hold_steps = 0
    c.agent.margin = 0.0
    # validation episodes (seed 999) of the seed-0 trainings, c_maze / table
    # / open_room: 0.805 / 0.84 / 0.95 before (on the test seed); the
    # controller fitted to one-step targets only: table 0.82 -> 0.96 (the
    # 1..3-step targets blurred its direction at walls); with the stall
    # breaker counting returns to any earlier observation: 1.00 / 1.00 /
    # 1.00 (c_maze was 0.86 with stalls only); 200 practice episodes did
    # not help (c_maze 0.85, with an earlier two-step version of the rule)
    # and are off (RESULTS.md)
    c.controller.max_offset = 1
    c.agent.break_stalls = True
    c.agent.break_cycles = True
    c.agent.practice_episodes = 0
    # the VAE baseline trained 4x the old 1 200 steps, where its held-out
    # loss has flattened (experiments.vae_convergence, RESULTS.md)
    c.eval.vae_steps = 4800

  if smoke:
    c.data.n_rollouts = 100
    c.local_metric.steps = 2000
    c.local_metric.checkpoint_every = 1000
    c.graph.num_neighbors = 64
    c.plan2vec.checkpoint_every = 1000
    c.eval.episodes = 200
    c.eval.vae_steps = 300
    c.eval.closed_loop_episodes = 0  # the suite's budget; tests set it
    c.agent.practice_episodes = 0
    c.controller.steps = 500
    if image:
      c.plan2vec.steps = 2000
  return c
