r"""A generated city standing in for StreetLearn, rendered by MuJoCo.

The city is a street grid: `avenues` north-south streets and `streets`
east-west ones, BLOCK_SEGMENTS node gaps of SPACING_M (10 m) between
intersections, so the panorama nodes are the lattice points on the streets
and the street graph links lattice neighbours. The blocks between streets
(plus one ring of blocks outside the outermost streets, so edge streets
look like inner ones) hold box buildings. Their look does not reveal
position: each block is a copy of one of a few block templates (`templates`),
each lot of a template is one of FACADES (a colour and window pattern) with
its own height, templates are dealt to blocks at random, and each lot of a
block redraws its height and facade with probability `variation`. Two nodes
at the same spot of two blocks of one template see almost the same street, so
pixel similarity is a poor guide to where a view was taken. Lighting is one
fixed directional light plus ambient (no shadows), the same for every node.

Each panorama is rendered from the node at CAMERA_HEIGHT_M as a cube map (six
90° cameras on a mocap rig, FACE_SIZE pixels square), resampled bilinearly
to a 208×416 equirectangular image like StreetLearn's (row 0 looks straight
up, the centre column north: heading 0), and saved as a JPEG.
Latitude and longitude put the grid in lower Manhattan (metres to degrees at
ORIGIN_LAT). The output folder is in the plain layout of
p2v_jax.data.streetlearn (panoramas.csv, images/<id>.jpg) plus meta.json:
the grid, node_spacing_deg (lat-corrected degrees, what the loader's
radius_spacings counts in), the street graph's `edges` (pairs of row
indices of panoramas.csv), and `aliasing`: the fraction of nodes whose
nearest other view in pixel space (64×64 grey as the loader decodes it, L2)
lies more than ALIAS_HOPS hops away on the street graph.

Usage:
  python -m data_gen.streetlearn --size=tiny|small|medium --out=DIR \
      [--seed=0 --templates=3 --variation=0.3 --overwrite]
Load with p2v_jax.data.streetlearn.load_streetlearn(DIR, "all").
"""

from __future__ import annotations

from collections.abc import Callable
import dataclasses
import io
import json
import math
import os
import sys
import tempfile
import time
from typing import Any

from absl import app
from absl import flags
import numpy as np
from PIL import Image
from scipy.sparse import csgraph
from scipy.sparse import csr_matrix

# data_gen.render sets MUJOCO_GL (when unset) before mujoco is imported.
from data_gen import render as render_lib
import mujoco  # pylint: disable=g-bad-import-order,wrong-import-order
from p2v_jax.data import streetlearn as sl

# (avenues, streets): intersections along x (east) and y (north).
SIZES = {"tiny": (2, 3), "small": (4, 6), "medium": (5, 9)}
SPACING_M = 10.0
BLOCK_SEGMENTS = 7
STREET_HALF_WIDTH_M = 10.0
CAMERA_HEIGHT_M = 2.5
PANORAMA_HEIGHT, PANORAMA_WIDTH = 208, 416
FACE_SIZE = 128
JPEG_QUALITY = 90
DEFAULT_TEMPLATES = 3
DEFAULT_VARIATION = 0.3
ALIAS_HOPS = 5
# The centre of the "tiny" subset's bounding box (the city is centred there).
ORIGIN_LAT, ORIGIN_LNG = 40.72965, -73.996
M_PER_DEG_LAT = 111_132.0
M_PER_DEG_LNG = M_PER_DEG_LAT * math.cos(math.radians(ORIGIN_LAT))
# Facade types: wall RGB, window RGB, window width and height (fractions of
# a 3 m bay and a 3.5 m storey).
FACADES = (
    ((185, 95, 70), (45, 50, 60), 0.45, 0.5),      # brick (grey 119)
    ((215, 205, 180), (70, 80, 95), 0.55, 0.55),   # limestone (205)
    ((150, 150, 150), (40, 45, 55), 0.8, 0.35),    # concrete, ribbons (150)
    ((60, 80, 100), (35, 45, 60), 0.9, 0.8),       # glass (76)
)
BAY_M, STOREY_M = 3.0, 3.5
HEIGHTS_M = (10.5, 14.0, 17.5, 24.5, 35.0, 52.5)
ROAD_RGB = (0.3, 0.3, 0.31)


@dataclasses.dataclass(frozen=True)
class City:
  """A city of P panorama nodes.

  xy: float64 [P, 2] metres (x east, y north); lat, lng: float64 [P];
  edges: int64 [E, 2] street graph (i < j); buildings: float64 [B, 6]
  (centre x, y, z, half sizes) with facade int64 [B].
  """

  size: str
  seed: int
  avenues: int
  streets: int
  templates: int
  variation: float
  xy: np.ndarray
  lat: np.ndarray
  lng: np.ndarray
  edges: np.ndarray
  buildings: np.ndarray
  facade: np.ndarray


def _block_template(rng: np.random.Generator) -> list[tuple]:
  """Lots of one block: (x0, x1, y0, y1) in [0, 1] of the block, height,
  facade."""
  def cuts(low, high):
    parts = int(rng.integers(low, high + 1))
    widths = rng.uniform(0.6, 1.4, parts)
    return np.concatenate([[0.0], np.cumsum(widths) / widths.sum()])

  xs, ys = cuts(2, 4), cuts(2, 3)
  lots = []
  for a in range(len(xs) - 1):
    for b in range(len(ys) - 1):
      lots.append((xs[a], xs[a + 1], ys[b], ys[b + 1],
                   float(rng.choice(HEIGHTS_M)),
                   int(rng.integers(len(FACADES)))))
  return lots


def make_city(size: str = "tiny", seed: int = 0,
              templates: int = DEFAULT_TEMPLATES,
              variation: float = DEFAULT_VARIATION) -> City:
  """The street grid, its panorama nodes and buildings (no rendering).

  Args:
    size: a key of SIZES.
    seed: seeds the templates, their dealing and the variations.
    templates: number of distinct block templates.
    variation: chance that a lot of a block redraws its height and facade
      instead of copying its template (0: exact copies).

  Raises:
    ValueError: unknown size, templates < 1 or variation outside [0, 1].
  """
  if size not in SIZES:
    raise ValueError(f"unknown size {size!r}; expected one of {list(SIZES)}")
  if templates < 1:
    raise ValueError(f"templates must be >= 1, got {templates}")
  if not 0 <= variation <= 1:
    raise ValueError(f"variation must be in [0, 1], got {variation}")
  avenues, streets = SIZES[size]
  rng = np.random.default_rng(seed)
  nx, ny = (avenues - 1) * BLOCK_SEGMENTS, (streets - 1) * BLOCK_SEGMENTS
  gx, gy = np.meshgrid(np.arange(nx + 1), np.arange(ny + 1))
  on_street = (gx % BLOCK_SEGMENTS == 0) | (gy % BLOCK_SEGMENTS == 0)
  lattice = np.stack([gx[on_street], gy[on_street]], axis=1)  # row-major y, x
  slot = -np.ones((ny + 1, nx + 1), np.int64)
  slot[lattice[:, 1], lattice[:, 0]] = np.arange(len(lattice))
  edges = []
  for i, (x, y) in enumerate(lattice):
    for dx, dy in ((1, 0), (0, 1)):
      if x + dx <= nx and y + dy <= ny and slot[y + dy, x + dx] >= 0:
        edges.append((i, int(slot[y + dy, x + dx])))
  xy = lattice.astype(np.float64) * SPACING_M
  extent = xy.max(axis=0)
  lng = ORIGIN_LNG + (xy[:, 0] - extent[0] / 2) / M_PER_DEG_LNG
  lat = ORIGIN_LAT + (xy[:, 1] - extent[1] / 2) / M_PER_DEG_LAT

  block = BLOCK_SEGMENTS * SPACING_M
  inner = block - 2 * STREET_HALF_WIDTH_M
  kinds = [_block_template(rng) for _ in range(templates)]
  deal = rng.integers(templates, size=(avenues + 1, streets + 1))
  boxes, facade = [], []
  for i in range(-1, avenues):
    for j in range(-1, streets):
      x0 = i * block + STREET_HALF_WIDTH_M
      y0 = j * block + STREET_HALF_WIDTH_M
      for a0, a1, b0, b1, height, kind in kinds[deal[i + 1, j + 1]]:
        if rng.uniform() < variation:
          height = float(rng.choice(HEIGHTS_M))
          kind = int(rng.integers(len(FACADES)))
        boxes.append((x0 + inner * (a0 + a1) / 2, y0 + inner * (b0 + b1) / 2,
                      height / 2, inner * (a1 - a0) / 2,
                      inner * (b1 - b0) / 2, height / 2))
        facade.append(kind)
  return City(size=size, seed=seed, avenues=avenues, streets=streets,
              templates=templates, variation=variation, xy=xy, lat=lat, lng=lng,
              edges=np.array(edges, np.int64).reshape(-1, 2),
              buildings=np.array(boxes), facade=np.array(facade, np.int64))


def _facade_png(path: str, wall, window, width: float, height: float) -> None:
  tile = np.empty((35, 30, 3), np.uint8)
  tile[:] = wall
  top = round(35 * (1 - height) / 2)
  side = round(30 * (1 - width) / 2)
  tile[top:35 - top, side:30 - side] = window
  Image.fromarray(tile).save(path)


# Cube faces: forward and up directions (x east, y north, z up).
CUBE_FACES = (
    ("north", (0, 1, 0), (0, 0, 1)), ("east", (1, 0, 0), (0, 0, 1)),
    ("south", (0, -1, 0), (0, 0, 1)), ("west", (-1, 0, 0), (0, 0, 1)),
    ("up", (0, 0, 1), (0, -1, 0)), ("down", (0, 0, -1), (0, 1, 0)),
)


def equirect_lookup(height: int = PANORAMA_HEIGHT, width: int = PANORAMA_WIDTH,
                    face_size: int = FACE_SIZE) -> tuple[np.ndarray, ...]:
  """Where each equirectangular pixel falls on the cube faces.

  Row r looks at elevation 90° - (r + 0.5) · 180° / H, column c at heading
  -180° + (c + 0.5) · 360° / W (clockwise from north; the centre column
  looks north).

  Returns:
    face: int64 [H, W]; row, col: float64 [H, W] face pixel coordinates
    (pixel centres at integers, row 0 at the top of the face).
  """
  elevation = np.radians(90 - (np.arange(height) + 0.5) * 180 / height)
  heading = np.radians(-180 + (np.arange(width) + 0.5) * 360 / width)
  el, hd = np.meshgrid(elevation, heading, indexing="ij")
  d = np.stack([np.sin(hd) * np.cos(el), np.cos(hd) * np.cos(el),
                np.sin(el)], axis=-1)  # [H, W, 3]
  forward = np.array([f for _, f, _ in CUBE_FACES], np.float64)  # [6, 3]
  up = np.array([u for _, _, u in CUBE_FACES], np.float64)
  right = np.cross(forward, up)
  face = np.argmax(d @ forward.T, axis=-1)  # [H, W]
  depth = np.sum(d * forward[face], axis=-1)
  u = np.sum(d * right[face], axis=-1) / depth  # in [-1, 1]
  v = np.sum(d * up[face], axis=-1) / depth
  col = (u + 1) / 2 * face_size - 0.5
  row = (1 - v) / 2 * face_size - 0.5
  return face, row, col


def _bilinear_table(face: np.ndarray, row: np.ndarray, col: np.ndarray,
                    size: int) -> tuple[np.ndarray, np.ndarray]:
  """Flat indices int64 [4, H*W] into [6*S*S] pixels, weights float32
  [4, H*W, 1], of bilinear sampling at equirect_lookup's coordinates."""
  row = np.clip(row, 0, size - 1).reshape(-1)
  col = np.clip(col, 0, size - 1).reshape(-1)
  face = face.reshape(-1)
  r0 = np.minimum(np.floor(row).astype(np.int64), size - 2)
  c0 = np.minimum(np.floor(col).astype(np.int64), size - 2)
  fr, fc = row - r0, col - c0
  base = face * size * size
  index = np.stack([base + r0 * size + c0, base + r0 * size + c0 + 1,
                    base + (r0 + 1) * size + c0,
                    base + (r0 + 1) * size + c0 + 1])
  weight = np.stack([(1 - fr) * (1 - fc), (1 - fr) * fc, fr * (1 - fc),
                     fr * fc]).astype(np.float32)[..., None]
  return index, weight


def build_mjcf(city: City, texture_dir: str) -> str:
  """MJCF of the city (writes the facade textures into texture_dir)."""
  assets = []
  for k, facade in enumerate(FACADES):
    path = os.path.join(texture_dir, f"facade_{k}.png")
    _facade_png(path, *facade)
    assets.append(f'<texture name="facade_{k}" type="2d" file="{path}"/>')
    assets.append(f'<material name="facade_{k}" texture="facade_{k}" '
                  f'texrepeat="{1 / BAY_M:.6g} {1 / STOREY_M:.6g}" '
                  'texuniform="true" specular="0" shininess="0"/>')
  geoms = [
      f'<geom type="box" material="facade_{kind}" pos="{b[0]:.4f} {b[1]:.4f} '
      f'{b[2]:.4f}" size="{b[3]:.4f} {b[4]:.4f} {b[5]:.4f}"/>'
      for b, kind in zip(city.buildings, city.facade)]
  lo = city.buildings[:, :2].min(axis=0) - 100
  hi = city.buildings[:, :2].max(axis=0) + 100
  centre, half = (lo + hi) / 2, (hi - lo) / 2
  cameras = []
  for name, forward, up in CUBE_FACES:
    right = np.cross(forward, up)
    axes = " ".join(f"{a:g}" for a in (*right, *up))
    cameras.append(f'<camera name="{name}" xyaxes="{axes}" fovy="90"/>')
  road = " ".join(f"{c:.3f}" for c in ROAD_RGB)
  newline = "\n    "
  return f"""\
<mujoco model="p2v_city_{city.size}">
  <statistic extent="100" center="{centre[0]:.1f} {centre[1]:.1f} 0"/>
  <visual>
    <global offwidth="{FACE_SIZE}" offheight="{FACE_SIZE}"/>
    <quality offsamples="0"/>
    <map znear="0.002" zfar="15"/>
    <headlight ambient="0.5 0.5 0.5" diffuse="0 0 0" specular="0 0 0"/>
  </visual>
  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.62 0.76 0.95"
             rgb2="0.95 0.96 1" width="32" height="32"/>
    {newline.join(assets)}
  </asset>
  <default><geom contype="0" conaffinity="0"/></default>
  <worldbody>
    <light directional="true" dir="0.3 0.55 -1" diffuse="0.6 0.6 0.6"
           specular="0 0 0" castshadow="false"/>
    <geom name="road" type="box" pos="{centre[0]:.1f} {centre[1]:.1f} -0.05"
          size="{half[0]:.1f} {half[1]:.1f} 0.05" rgba="{road} 1"/>
    {newline.join(geoms)}
    <body name="rig" mocap="true" pos="0 0 {CAMERA_HEIGHT_M}">
      {newline.join(cameras)}
    </body>
  </worldbody>
</mujoco>
"""


def render_panoramas(city: City,
                     progress: Callable[[str], None] | None = None
                     ) -> list[bytes]:
  """One equirectangular JPEG (208×416 RGB) per node, in node order.

  Raises:
    render_lib.RenderError: no offscreen GL context (names the packages).
  """
  with tempfile.TemporaryDirectory() as texture_dir:
    model = mujoco.MjModel.from_xml_string(build_mjcf(city, texture_dir))
  data = mujoco.MjData(model)
  renderer = render_lib.open_renderer(model, FACE_SIZE, FACE_SIZE,
                                      keep_skybox=True)
  index, weight = _bilinear_table(*equirect_lookup(), FACE_SIZE)
  faces = np.empty((len(CUBE_FACES), FACE_SIZE, FACE_SIZE, 3), np.uint8)
  jpegs, began = [], time.perf_counter()
  try:
    for n, (x, y) in enumerate(city.xy):
      data.mocap_pos[0] = (x, y, CAMERA_HEIGHT_M)
      mujoco.mj_kinematics(model, data)
      mujoco.mj_camlight(model, data)  # cameras follow the rig
      for k, (name, _, _) in enumerate(CUBE_FACES):
        renderer.update_scene(data, camera=name)
        renderer.render(out=faces[k])
      pixels = faces.reshape(-1, 3)[index].astype(np.float32)  # [4, HW, 3]
      panorama = np.rint(np.sum(pixels * weight, axis=0)).astype(np.uint8)
      buffer = io.BytesIO()
      Image.fromarray(panorama.reshape(PANORAMA_HEIGHT, PANORAMA_WIDTH, 3)
                     ).save(buffer, "JPEG", quality=JPEG_QUALITY)
      jpegs.append(buffer.getvalue())
      if progress is not None and ((n + 1) % 50 == 0 or n + 1 == len(city.xy)):
        rate = (n + 1) / max(time.perf_counter() - began, 1e-9)
        progress(f"rendered {n + 1}/{len(city.xy)} panoramas "
                 f"({rate:.1f}/s)")
  finally:
    renderer.close()
  return jpegs


def hop_distances(count: int, edges: np.ndarray) -> np.ndarray:
  """int64 [P, P] BFS hops on the street graph (-1 if unreachable)."""
  adjacency = csr_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])),
                         shape=(count, count))
  hops = csgraph.shortest_path(adjacency, directed=False, unweighted=True)
  return np.where(np.isfinite(hops), hops, -1).astype(np.int64)


def aliasing(grey: np.ndarray, edges: np.ndarray,
             far_hops: int = ALIAS_HOPS) -> dict[str, Any]:
  """How often the nearest other view in pixel space is far on the graph.

  Args:
    grey: uint8 [P, S, S] views (P >= 2).
    edges: int [E, 2] street graph.
    far_hops: "far" means more than this many hops (or unreachable).

  Returns:
    fraction_far, fraction_adjacent (nearest view is a graph neighbour),
    median_hops, far_hops.
  """
  flat = grey.reshape(len(grey), -1).astype(np.float64)
  sq = np.sum(flat**2, axis=1)
  d2 = sq[:, None] + sq[None, :] - 2 * flat @ flat.T
  np.fill_diagonal(d2, np.inf)
  nearest = np.argmin(d2, axis=1)
  hops = hop_distances(len(grey), edges)[np.arange(len(grey)), nearest]
  far = (hops > far_hops) | (hops < 0)
  return dict(fraction_far=float(far.mean()),
              fraction_adjacent=float(np.mean(hops == 1)),
              median_hops=float(np.median(np.where(hops < 0, 10**6, hops))),
              far_hops=int(far_hops), metric="L2, 64x64 grey as loaded")


def city_meta(city: City, alias: dict[str, Any]) -> dict[str, Any]:
  """meta.json of a generated folder (deterministic: no timings)."""
  spacing_deg = sl.median_spacing(sl.corrected_xy(city.lng, city.lat))
  return dict(
      source="data_gen.streetlearn", size=city.size, seed=city.seed,
      n_panoramas=len(city.xy), avenues=city.avenues,
      streets=city.streets, block_segments=BLOCK_SEGMENTS,
      node_spacing_m=SPACING_M, node_spacing_deg=spacing_deg,
      street_half_width_m=STREET_HALF_WIDTH_M, templates=city.templates,
      variation=city.variation,
      facades=len(FACADES), buildings=len(city.buildings),
      origin_lat=ORIGIN_LAT, origin_lng=ORIGIN_LNG,
      m_per_deg_lat=M_PER_DEG_LAT, m_per_deg_lng=M_PER_DEG_LNG,
      camera=dict(height_m=CAMERA_HEIGHT_M, cube_face_px=FACE_SIZE,
                  projection="equirectangular", heading_deg=0.0,
                  panorama=[PANORAMA_HEIGHT, PANORAMA_WIDTH]),
      load_subset="all", aliasing=alias, edges=city.edges.tolist())


def generate(out: str, size: str = "tiny", seed: int = 0,
             templates: int = DEFAULT_TEMPLATES,
             variation: float = DEFAULT_VARIATION, overwrite: bool = False,
             progress: Callable[[str], None] | None = None
             ) -> dict[str, Any]:
  """Builds, renders, measures and writes one city folder; returns its meta.

  Raises:
    ValueError: bad size / templates; DataError: out exists.
    render_lib.RenderError: no offscreen GL context.
  """
  if os.path.lexists(out) and not overwrite:
    raise sl.DataError(f"{os.path.abspath(out)}: already exists (pass "
                       "--overwrite to replace it)")
  city = make_city(size, seed, templates, variation)
  if progress is not None:
    progress(f"city {size}: {len(city.xy)} panoramas, {len(city.edges)} "
             f"street edges, {len(city.buildings)} buildings")
  jpegs = render_panoramas(city, progress)
  grey = np.stack([sl.decode_panorama(j, f"panorama {k}")
                   for k, j in enumerate(jpegs)])
  meta = city_meta(city, aliasing(grey, city.edges))
  ids = [f"{k:05d}" for k in range(len(jpegs))]
  with sl.staged_folder(out, overwrite=overwrite) as tmp:
    os.mkdir(os.path.join(tmp, "images"))
    for pid, jpeg in zip(ids, jpegs):
      with open(os.path.join(tmp, "images", f"{pid}.jpg"), "wb") as f:
        f.write(jpeg)
    sl.write_panoramas_csv(os.path.join(tmp, "panoramas.csv"), ids, city.lat,
                           city.lng, np.zeros(len(ids)))
    with open(os.path.join(tmp, "meta.json"), "w", encoding="utf-8") as f:
      json.dump(meta, f, indent=1)
  return meta


def define_flags() -> None:
  """The binary's flags (defined only when run as a program)."""
  flags.DEFINE_enum("size", "tiny", list(SIZES), "City size.")
  flags.DEFINE_string("out", None, "Output folder (must not exist).")
  flags.DEFINE_integer("seed", 0, "Random seed (buildings and templates).")
  flags.DEFINE_integer("templates", DEFAULT_TEMPLATES,
                       "Number of distinct block templates.")
  flags.DEFINE_float("variation", DEFAULT_VARIATION,
                     "Chance that a lot departs from its block template.")
  flags.DEFINE_bool("overwrite", False, "Replace --out when it exists.")
  flags.mark_flag_as_required("out")


def main(argv: list[str]) -> int:
  """Generates one city folder; returns the exit status."""
  if len(argv) > 1:
    raise app.UsageError(f"unexpected arguments: {argv[1:]}")
  args = flags.FLAGS
  began = time.perf_counter()
  try:
    meta = generate(args.out, size=args.size, seed=args.seed,
                    templates=args.templates, variation=args.variation,
                    overwrite=args.overwrite,
                    progress=lambda line: print(line, flush=True))
  except (ValueError, render_lib.RenderError) as e:
    print(f"error: {' '.join(str(e).split())}", file=sys.stderr)
    return 1
  alias = meta["aliasing"]
  print(f"wrote {args.out}: {meta['n_panoramas']} panoramas in "
        f"{time.perf_counter() - began:.1f} s; aliasing fraction_far="
        f"{alias['fraction_far']:.3f} (nearest view > {alias['far_hops']} "
        f"hops away), fraction_adjacent={alias['fraction_adjacent']:.3f}")
  return 0


if __name__ == "__main__":
  define_flags()
  app.run(main)
