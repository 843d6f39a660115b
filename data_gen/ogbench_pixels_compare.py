"""Our PointMaze pixel frames against OGBench's own renderer.

`compare_with_ogbench` renders random states with
data_gen.ogbench_pixels.PixelRenderer and with OGBench's env.render() and
says how and where the frames differ (and how they would with shadows
off); `ball_footprint` counts the pixels one full-speed step changes;
`run_comparison` does both for each of COMPARE_DATASETS, times
`write_pixel_dataset`, and writes DIR/compare.json and
DIR/compare_<maze>.png:

  python -m data_gen.ogbench_pixels_compare --out=DIR
"""

from __future__ import annotations

import io
import os
import sys
import tempfile
import time

from absl import app
from absl import flags
import numpy as np

from data_gen import render  # sets MUJOCO_GL; before mujoco, see render
from data_gen import ogbench_maze
from data_gen.ogbench_pixels import (
    CHANGE_THRESHOLD, SHADOW_SIZE, _OFF_VIEW_XY, PixelRenderer, _close_env,
    changed_pixels, make_pixel_env, make_state_env, maze_of,
    write_pixel_dataset)
from p2v_jax import files
from p2v_jax.data import ogbench_files

COMPARE_DATASETS = ("pointmaze-medium-navigate-v0",
                    "pointmaze-large-navigate-v0")


def sample_states(name: str, n: int, seed: int = 0) -> tuple[np.ndarray,
                                                             str]:
  """n agent positions float [n, 2] and where they came from: random
  frames' qpos of the dataset file at OGBench's default path when `name`
  is a dataset and the file is there, else free cells' centres plus
  uniform noise of +-1/4 cell (OGBench's start noise)."""
  rng = np.random.default_rng(seed)
  path = None
  if name not in ogbench_maze.MAZES:
    path = ogbench_files.default_path(name)
  if path is not None and os.path.exists(path):
    with np.load(path, allow_pickle=False) as f:
      key = "qpos" if "qpos" in f.files else "observations"
      positions = f[key][:, :2]
    rows = rng.choice(len(positions), size=n, replace=False)
    return (positions[rows].astype(np.float64),
            f"{key} of {n} random frames of {path}")
  env = make_state_env(name)
  free, _ = ogbench_maze.cells(env.maze_map)
  unit = env._maze_unit  # pylint: disable=protected-access
  cells = np.asarray([env.ij_to_xy(free[i])
                      for i in rng.integers(len(free), size=n)])
  env.close()
  return (cells + rng.uniform(-unit / 4, unit / 4, size=(n, 2)),
          "free cells' centres + U(-1/4, 1/4) cell")


def _ogbench_frames(env, xy: np.ndarray) -> tuple[np.ndarray, float]:
  """OGBench's own frames (env.render() after set_state, shadows on) and
  the seconds they took."""
  frames = []
  start = time.perf_counter()
  for position in xy:
    env.set_state(np.asarray(position, np.float64), np.zeros(2))
    frames.append(env.render().copy())
  return np.stack(frames), time.perf_counter() - start


def _differences(ours: np.ndarray, theirs: np.ndarray, ball: np.ndarray,
                 near_ball_px: float = 4.0) -> dict:
  """Statistics of ours vs theirs uint8 [n, S, S, 3]; ball float [n, 2]
  the ball centre's (row, column) in each frame."""
  diff = np.abs(ours.astype(np.int16) - theirs.astype(np.int16))
  changed = diff.max(axis=-1) > CHANGE_THRESHOLD
  size = ours.shape[1]
  rows, columns = np.mgrid[:size, :size]
  distance = np.hypot(rows[None] - ball[:, 0, None, None],
                      columns[None] - ball[:, 1, None, None])
  far = distance > near_ball_px
  frame, row, column = np.nonzero(changed)
  out = dict(
      mean_abs_diff=float(diff.mean()),
      max_abs_diff=int(diff.max()),
      frac_pixels_changed=float(changed.mean()),
      frames_with_changed_pixels=int(changed.any(axis=(1, 2)).sum()),
      changed_pixels_per_frame_max=int(changed.sum(axis=(1, 2)).max()),
      near_ball_px=near_ball_px,
      max_abs_diff_away_from_ball=int(diff.max(axis=-1)[far].max()),
      mean_abs_diff_away_from_ball=float(diff[far].mean()))
  if len(frame):
    centre = (size - 1) / 2
    offset = np.stack([row - ball[frame, 0], column - ball[frame, 1]], 1)
    to_centre = centre - ball[frame]
    brightness = (ours[frame, row, column].astype(np.int32).sum(-1)
                  - theirs[frame, row, column].astype(np.int32).sum(-1))
    out.update(
        changed_pixel_max_distance_to_ball=float(
            distance[frame, row, column].max()),
        changed_pixels_on_image_centre_side_of_ball=float(
            ((offset * to_centre).sum(1) > 0).mean()),
        changed_pixels_darker_in_ogbench=float((brightness > 0).mean()))
  return out


def _brightness_ratio(theirs: np.ndarray, ours: np.ndarray) -> float:
  """Median theirs / ours over channels neither saturates nor leaves
  dark (the floor, mostly)."""
  a, b = theirs.astype(np.float64), ours.astype(np.float64)
  usable = (a < 250) & (b < 250) & (b > 20)
  return float(np.median(a[usable] / b[usable]))


def _describe(stats: dict, shadows_off: dict) -> str:
  """One paragraph: where ours and OGBench's frames differ."""
  if not stats["frames_with_changed_pixels"]:
    where = f"No pixel differs by more than {CHANGE_THRESHOLD}"
  else:
    where = (
        f"{stats['frames_with_changed_pixels']} of {stats['n']} frames have "
        f"pixels that differ by > {CHANGE_THRESHOLD} (at most "
        f"{stats['changed_pixels_per_frame_max']} a frame), all within "
        f"{stats['changed_pixel_max_distance_to_ball']:.1f} px of the "
        f"ball's centre, "
        f"{stats['changed_pixels_on_image_centre_side_of_ball']:.0%} on "
        f"the side facing the image centre, "
        f"{stats['changed_pixels_darker_in_ogbench']:.0%} darker in "
        f"OGBench's: pixels on the ball's outline, part ball, part the "
        f"floor in its shadow (the light shines straight down; the "
        f"perspective camera sees a sliver of floor under the ball's near "
        f"side), shadowed from a {stats['shadow_size']}^2 shadow map here "
        f"and a 4096^2 one in OGBench")
  return (
      f"{where}. Farther than {stats['near_ball_px']:g} px from the ball "
      f"no channel differs by more than "
      f"{stats['max_abs_diff_away_from_ball']}. With shadows switched off "
      f"(one pass), the floor would be "
      f"{shadows_off['ogbench_brightness_ratio']:.2f}x darker than "
      f"OGBench's: mean |diff| {shadows_off['mean_abs_diff']:.1f}, "
      f"{shadows_off['frac_pixels_changed']:.0%} of pixels changed")


def compare_with_ogbench(name: str, n: int = 64, seed: int = 0,
                         figure_path: str | None = None) -> dict:
  """Our frames against OGBench's own for n random states.

  Args:
    name: dataset or maze name (dataset states where its file exists).
    n: states.
    seed: seed of the states.
    figure_path: if given, a PNG of the frames that differ most is
      written there (`write_comparison_figure`).

  Returns:
    dict: mean_abs_diff (per pixel-channel, 0-255), frac_pixels_changed
    (max-channel difference > CHANGE_THRESHOLD), ours_frames_per_s,
    ogbench_frames_per_s, description, the same statistics for one
    pass with shadows off (shadows_off), and more.
  """
  xy, source = sample_states(name, n, seed)
  env = make_pixel_env(name)
  try:
    env.render()  # warm up before timing
    theirs, ogbench_seconds = _ogbench_frames(env, xy)
  finally:
    _close_env(env)
  with PixelRenderer(name) as renderer:
    renderer.render(xy[:1])
    start = time.perf_counter()
    ours = renderer.render(xy)
    ours_seconds = time.perf_counter() - start
    ball = renderer.ball_pixel(xy)
  with PixelRenderer(name, shadows=False) as shadowless:
    shadowless.render(xy[:1])
    start = time.perf_counter()
    no_shadows = shadowless.render(xy)
    no_shadows_seconds = time.perf_counter() - start
  stats = dict(n=n, shadow_size=SHADOW_SIZE,
               **_differences(ours, theirs, ball))
  off = _differences(no_shadows, theirs, ball)
  off.update(frames_per_s=n / no_shadows_seconds,
             ogbench_brightness_ratio=_brightness_ratio(theirs, no_shadows))
  result = dict(
      dataset=name, seed=seed, states=source,
      change_threshold=CHANGE_THRESHOLD, **stats,
      ours_frames_per_s=n / ours_seconds,
      ogbench_frames_per_s=n / ogbench_seconds,
      ogbench_brightness_ratio=_brightness_ratio(theirs, ours),
      description=_describe(stats, off),
      shadows_off=off)
  if figure_path is not None:
    worst = np.argsort(-changed_pixels(ours, theirs).sum(axis=(1, 2)),
                       kind="stable")[:4]
    write_comparison_figure(
        figure_path, ours[worst], theirs[worst],
        title=f"{name}: ours | OGBench env.render() | |difference| x4")
  return result


def write_comparison_figure(path: str, ours: np.ndarray,
                            theirs: np.ndarray, title: str = "") -> None:
  """A PNG with one row per frame: ours | theirs | |difference| x 4.

  Args:
    path: the .png to write (atomically).
    ours, theirs: uint8 [R, S, S, 3] frames.
    title: figure title.
  """
  import matplotlib  # pylint: disable=import-outside-toplevel
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # pylint: disable=import-outside-toplevel
  rows = len(ours)
  fig, axes = plt.subplots(rows, 3, figsize=(6, 2 * rows + 0.4),
                           squeeze=False)
  diff = np.abs(ours.astype(np.int16) - theirs.astype(np.int16))
  amplified = np.minimum(diff * 4, 255).astype(np.uint8)
  changed = changed_pixels(ours, theirs).sum(axis=(1, 2))
  for r in range(rows):
    for c, (image, label) in enumerate(
        ((ours[r], "ours"), (theirs[r], "OGBench"),
         (amplified[r], f"|diff| x4 ({changed[r]} px > {CHANGE_THRESHOLD})"))):
      axes[r, c].imshow(image, interpolation="nearest")
      axes[r, c].set_title(label, fontsize=7)
      axes[r, c].set_xticks([])
      axes[r, c].set_yticks([])
  fig.suptitle(title, fontsize=8)
  fig.tight_layout()
  buffer = io.BytesIO()
  fig.savefig(buffer, format="png", dpi=120)
  plt.close(fig)
  with files.atomic_write(path, "wb") as f:
    f.write(buffer.getvalue())


def ball_footprint(name: str, n: int = 200, seed: int = 0) -> dict:
  """Pixels that one full-speed env step changes, in our frames.

  n random states (`sample_states`), each stepped once by OGBench's env
  physics (set_state with zero velocity, env.step) with a random
  full-speed action (uniform direction, unit norm, inside [-1, 1]^2);
  the frames before and after are ours.

  Returns:
    dict: changed_pixels_median, changed_pixels_mean (max-channel
    difference > CHANGE_THRESHOLD), ball_pixels_median (pixels the ball
    itself covers: frame with vs without it), step_length_median (world
    units) and step_pixels_median (ball centre's move in pixels), and
    the range of changed pixels.
  """
  xy, source = sample_states(name, n, seed)
  rng = np.random.default_rng(seed + 1)
  angle = rng.uniform(0, 2 * np.pi, size=n)
  actions = np.clip(np.stack([np.cos(angle), np.sin(angle)], axis=1), -1, 1)
  env = make_state_env(name)
  after = np.empty_like(xy)
  for k, (position, action) in enumerate(zip(xy, actions)):
    env.set_state(position, np.zeros(2))
    env.step(action)
    after[k] = env.get_xy()
  env.close()
  with PixelRenderer(name) as renderer:
    before_frames = renderer.render(xy)
    after_frames = renderer.render(after)
    empty = renderer.render(np.asarray([_OFF_VIEW_XY]))
    step_pixels = np.linalg.norm(renderer.ball_pixel(after)
                                 - renderer.ball_pixel(xy), axis=1)
  changed = changed_pixels(before_frames, after_frames).sum(axis=(1, 2))
  ball = changed_pixels(before_frames, empty).sum(axis=(1, 2))
  return dict(
      dataset=name, n=n, seed=seed, states=source,
      change_threshold=CHANGE_THRESHOLD,
      changed_pixels_median=float(np.median(changed)),
      changed_pixels_mean=float(changed.mean()),
      changed_pixels_min=int(changed.min()),
      changed_pixels_max=int(changed.max()),
      ball_pixels_median=float(np.median(ball)),
      step_length_median=float(np.median(np.linalg.norm(after - xy,
                                                        axis=1))),
      step_pixels_median=float(np.median(step_pixels)))


def _first_episodes_file(src_path: str, episodes: int, out_path: str) -> None:
  """The first `episodes` episodes of an OGBench file, as a file."""
  with np.load(src_path, allow_pickle=False) as f:
    arrays = {key: f[key] for key in f.files}
  ends = np.nonzero(arrays["terminals"])[0]
  keep = int(ends[min(episodes, len(ends)) - 1]) + 1
  files.savez(out_path, **{key: value[:keep]
                           for key, value in arrays.items()})


def run_comparison(out_dir: str, datasets: tuple[str, ...] = COMPARE_DATASETS,
                   n: int = 64, footprint_n: int = 200, seed: int = 0,
                   timing_episodes: int = 20, timing_stride: int = 10) -> dict:
  """`compare_with_ogbench` and `ball_footprint` for each dataset, and
  `write_pixel_dataset` timed on the first dataset's first
  `timing_episodes` episodes (in a temporary folder). Writes
  out_dir/compare.json and out_dir/compare_<maze>.png; returns the JSON's
  content."""
  import importlib.metadata  # pylint: disable=import-outside-toplevel
  result = dict(
      git=files.git_commit(),
      versions={package: importlib.metadata.version(package)
                for package in ("mujoco", "ogbench", "gymnasium", "numpy")},
      machine=dict(mujoco_gl=os.environ.get("MUJOCO_GL"),
                   cpus=os.cpu_count(),
                   load_average_at_start=list(os.getloadavg())),
      mazes={})
  for name in datasets:
    maze = maze_of(name)
    print(f"[compare] {name}", file=sys.stderr, flush=True)
    compare = compare_with_ogbench(
        name, n=n, seed=seed,
        figure_path=os.path.join(out_dir, f"compare_{maze}.png"))
    print(f"[compare] {name}: footprint", file=sys.stderr, flush=True)
    footprint = ball_footprint(name, n=footprint_n, seed=seed)
    result["mazes"][maze] = dict(compare=compare, footprint=footprint)
  name = datasets[0]
  src = ogbench_files.default_path(name)
  if not os.path.exists(src):
    raise ValueError(f"{src}: no such file (its first episodes time "
                     f"write_pixel_dataset)")
  with tempfile.TemporaryDirectory() as tmp:
    part = os.path.join(tmp, f"{name}.npz")
    _first_episodes_file(src, timing_episodes, part)
    print("[compare] timing write_pixel_dataset", file=sys.stderr,
          flush=True)
    timing = write_pixel_dataset(part, os.path.join(tmp, "pixels.npz"),
                                 timing_stride, dataset=name)
  result["dataset_writer"] = dict(dataset=name, episodes=timing_episodes,
                                  stride=timing_stride, **timing)
  result["machine"]["load_average_at_end"] = list(os.getloadavg())
  files.write_json(os.path.join(out_dir, "compare.json"), result)
  return result


def define_flags() -> None:
  flags.DEFINE_string("out", None, "Output folder: compare with OGBench's "
                      "renderer, measure the ball's footprint, time the "
                      "writer; write DIR/compare.json and "
                      "DIR/compare_<maze>.png.")


def main(argv: list[str]) -> int:
  del argv
  f = flags.FLAGS
  try:
    if not f.out:
      raise ValueError("--out=DIR is required")
    result = run_comparison(f.out)
    print(f"{os.path.join(f.out, 'compare.json')}: "
          f"{sorted(result['mazes'])}")
  except (ValueError, OSError, render.RenderError) as e:
    print(f"error: {' '.join(str(e).split())}", file=sys.stderr)
    return 1
  return 0


if __name__ == "__main__":
  define_flags()
  app.run(main)
