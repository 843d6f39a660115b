"""OGBench PointMaze configs: `get_config("<OGBench dataset name>[,smoke]")`.

  --config=experiments/configs/ogbench.py:pointmaze-large-stitch-v0
  --config=experiments/configs/ogbench.py:pointmaze-medium-navigate-v0,smoke
  --config=experiments/configs/ogbench.py:visual-pointmaze-large-navigate-v0

The dataset is read from --config.data_path, else from OGBench's data
directory (~/.ogbench/data/<name>.npz), else generated there by OGBench's
recipe (data_gen/ogbench_maze.py). Learned parts start from the c_maze_state
settings; what was changed, and on which validation data it was chosen, is
in BUILD.md ("OGBench settings").

`visual-pointmaze-<maze>-navigate-v0`: the same task from 64x64 frames of
OGBench's pixel view (data_gen/ogbench_pixels.py renders them), read as
their foreground keypoints (p2v_jax/data/pixel_keypoints.py). The frames
are every `pixels.stride`-th frame of the first `pixels.max_episodes`
episodes of the state dataset (DATA_DIR/visual-<dataset>-first200-every10.npz,
rendered when absent), and the controller's every frame of the first
`pixels.dense_episodes` (...-first20-every1.npz); every other setting is
the state config's.
"""

import ml_collections

from experiments.configs import nav


def get_config(arg: str = "pointmaze-medium-navigate-v0"
               ) -> ml_collections.ConfigDict:
  parts = arg.split(",")
  name, smoke = parts[0], "smoke" in parts[1:]
  unknown = [p for p in parts[1:] if p != "smoke"]
  pixels = name.startswith("visual-")
  name = name.removeprefix("visual-")
  bits = name.split("-")
  if pixels and bits[2:3] != ["navigate"]:
    raise ValueError(f"pixel configs are visual-pointmaze-<maze>-navigate-"
                     f"v0, got {arg!r}")
  if unknown or len(bits) != 4 or bits[0] != "pointmaze":
    raise ValueError(f"config arg must be '<OGBench PointMaze dataset name>"
                     f"[,smoke]' (e.g. pointmaze-large-stitch-v0), got "
                     f"{arg!r}")
  c = nav.get_config("c_maze_state")
  for key in ("layout", "obs", "eval", "data"):
    del c[key]
  c.family = "ogbench"
  c.dataset = name
  c.data_dir = "~/.ogbench/data"  # OGBench's standard data directory
  c.figures = True  # WORKDIR/episodes.png: evaluation episodes as executed

  # 10^5 nodes: the 64 nearest observations (L2) of each node are its
  # candidates, reranked by the local metric (O(N M), not O(N^2))
  c.graph.search = "candidates"
  c.graph.num_candidates = 64
  c.graph.num_neighbors = 48
  # graph nodes: a cover of the node set, no two nodes scoring below this
  # (0: every node, with its trajectory edges)
  c.graph.coverage = 0.5
  c.graph.min_cost = 1.0  # one unit per hop: least-cost paths = fewest hops

  c.data = ml_collections.ConfigDict()
  c.data.node_stride = 10  # nodes: every 10th frame (about 2 units apart)
  c.data.max_episodes = 0  # > 0: only the first episodes of the file
  c.data.generate_seed = 0  # the recipe's seed when the file is generated

  c.controller = ml_collections.ConfigDict()
  c.controller.hidden = (256, 256)
  c.controller.max_offset = 30  # target frames 1..30 ahead in training
  c.controller.steps = 3000
  c.controller.batch_size = 512
  c.controller.learning_rate = 1e-3
  c.controller.max_episodes = 0  # > 0: only the first episodes' frames

  c.agent = ml_collections.ConfigDict()
  c.agent.mode = "plan"  # or "greedy", "greedy_then_plan"
  # nodes nearest in Phi, reranked by the metric (where data is thin, Phi
  # can rank the nodes truly nearest past the 64th: BUILD.md)
  c.agent.prefilter = 128
  c.agent.lookahead = 2  # hops from the agent's node to its waypoint
  c.agent.patience = 50  # steps without a new low of Phi distance
  c.agent.full_speed = True  # rescale actions onto the box's boundary
  # localise on the node nearest the goal among those scoring within this
  # of the closest (0: the closest)
  c.agent.margin = 0.5
  # once told to head for the goal observation, keep heading for it
  c.agent.commit_to_goal = True
  # keep a waypoint up to this many steps, until reached (0: replan always)
  c.agent.hold_steps = 10
  # a plan whose cost-to-go sets no new low for this many steps drops the
  # edges it is stuck on, for that episode only, and replans (0: never)
  c.agent.prune_after = 0
  # the hop off the plan (greedy mode): greedy | lookahead | subgoal
  # (p2v_jax/planners.py), lookahead's depth in hops
  c.agent.planner = "greedy"
  c.agent.planner_depth = 2

  c.eval = ml_collections.ConfigDict()
  c.eval.episodes_per_task = 20  # OGBench's default (its paper runs use 50)
  c.eval.seed_offset = 1000  # evaluation seed = seed + this
  c.eval.validation_episodes = 50  # tuning goals: not the 5 tasks
  c.eval.validation_seed = 4242
  # validation (start, goal) cells: among those the -val.npz beside the
  # dataset visits ("val_file"; all free cells when it is absent) or all
  # free cells ("free_cells"), at least this fraction of the largest maze
  # distance among them apart (the tasks are long trips)
  c.eval.validation_goals = "val_file"
  c.eval.validation_min_fraction = 0.5
  # modes run on the validation goals (experiments.ogbench_tune compares
  # settings there; the 5 tasks are never used to choose)
  c.eval.validation_modes = ("plan",)

  if pixels:
    c.observation = "pixels"
    c.pixels = ml_collections.ConfigDict()
    # 200 episodes x every 10th frame = 20 200 frames (250 MB as uint8):
    # rendering all 10^6 frames would take ~6 h here and 12 GB
    c.pixels.max_episodes = 200
    c.pixels.stride = 10
    c.pixels.image_size = 64  # OGBench's pixel observations
    c.pixels.threshold = 8  # grey levels: pixel_keypoints.THRESHOLD
    # the controller's frames: every frame of the first 20 episodes (20 020
    # frames, <dataset>-dense.npz beside the node frames): inverse dynamics
    # needs targets 1..30 frames ahead, which every 10th frame lacks
    c.pixels.dense_episodes = 20
    c.pixels.dense_path = ""  # default: DATA_DIR/visual-<dataset>-first20-every1.npz
    c.data.node_stride = 1  # the frames are already every 10th
    # the stall rule on: from keypoints the localisation margin can place
    # the agent a cell ahead on its route, and the waypoint then lies
    # across a wall corner; chosen on validation goals (100 per seed,
    # medium: 0.92-0.97 -> 1.00 on 3 seeds; RESULTS.md, pixel PointMaze)
    c.agent.prune_after = 20
    c.eval.validation_episodes = 0  # the tasks' runs skip validation

  if smoke:
    c.data.max_episodes = 20
    c.local_metric.steps = 1000
    c.plan2vec.steps = 500
    c.controller.steps = 500
    c.eval.episodes_per_task = 2
    c.eval.validation_episodes = 0
    if pixels:
      c.pixels.max_episodes = 20
      c.pixels.dense_episodes = 2
  return c
