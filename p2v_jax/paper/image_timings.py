"""Timings of the image pieces: rendering, the siamese local metric, the
image neighbour search and Plan2Vec over its features.

Timed as stage_timings times the state pieces, with the networks of the
image config (siamese conv local metric, Phi an MLP head over its frozen
encoder). Rendering is timed by the caller (this module never imports
mujoco) and passed in as a dict. Entries (IMAGE_NAMES): `render_image`,
`local_metric_train_step_image`, `image_neighbor_search` and
`plan2vec_update_image`.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from p2v_jax import graph as graph_lib
from p2v_jax import local_metric as lm
from p2v_jax import models
from p2v_jax import nets
from p2v_jax import plan2vec as p2v
from p2v_jax.data import pairs as pairs_lib
from p2v_jax.paper import stage_timings as stages

Entry = dict[str, Any]
IMAGE_NAMES = ("render_image", "local_metric_train_step_image",
               "image_neighbor_search", "plan2vec_update_image")


def render_timing_from_meta(meta: dict[str, Any], images: int
                            ) -> dict[str, Any]:
  """The render timing that `generate(obs="image")` records in its meta.

  Args:
    meta: the dataset's meta (render_s, render_setup_s, image_size,
      mujoco_gl, as data_gen.navigation writes them).
    images: frames rendered (the dataset's frame count).

  Returns:
    The dict `bench_render` takes.

  Raises:
    ValueError: meta holds no render timing (not a freshly generated image
      dataset).
  """
  if "render_s" not in meta:
    raise ValueError("the image dataset's meta has no render timing "
                     "(render_s); pass render_timing to run_all")
  return dict(images=int(images), render_s=float(meta["render_s"]),
              setup_s=float(meta.get("render_setup_s", 0.0)),
              image_size=int(meta.get("image_size", 0)),
              mujoco_gl=str(meta.get("mujoco_gl", "")),
              source="data_gen.navigation.generate meta")


def bench_render(timing: dict[str, Any]) -> Entry:
  """`render_image` from a render timing measured by the caller.

  Args:
    timing: images (frames rendered), render_s (seconds rendering them,
      renderer set-up excluded); optional setup_s (opening the renderer),
      wall_s (the whole timed call, physics included), image_size,
      mujoco_gl and source.

  Returns:
    The entry, with images_per_s = images / render_s.
  """
  images, render_s = int(timing["images"]), float(timing["render_s"])
  entry = dict(
      name="render_image", n=images,
      image_size=int(timing.get("image_size", 0)),
      images_per_s=images / max(render_s, 1e-9), render_s=render_s,
      setup_s=float(timing.get("setup_s", 0.0)),
      mujoco_gl=str(timing.get("mujoco_gl", "")),
      source=str(timing.get("source", "caller")),
      note=("MuJoCo offscreen rendering of top-down grey frames on the host "
            "(not on the JAX device): one pass over the dataset's "
            "positions, renderer set-up (setup_s) excluded"),
      device=jax.devices()[0].platform, repeats=1,
      timing="one timed pass, measured by the caller")
  if "wall_s" in timing:
    entry["wall_s"] = float(timing["wall_s"])
  return entry


def _siamese(ctx: stages.Context) -> nets.SiameseMetric:
  model = ctx.metric.net.bind(ctx.metric_params)
  if not isinstance(model, nets.SiameseMetric):
    raise ValueError(  # noqa: TRY004 (local_metric.arch, not a caller's type)
        "the image benchmark needs the siamese local metric "
        "(local_metric.arch='siamese')")
  return model


def bench_local_metric_train_image(ctx: stages.Context) -> Entry:
  """Times the siamese chunk (one jitted step at a time), then trains on
  (untimed)."""
  s, ds, c = ctx.settings, ctx.dataset, ctx.config
  metric, params = models.build_local_metric(c, ds.obs, s.seed)
  ctx.metric, ctx.metric_params = metric, params
  encoder = _siamese(ctx).encoder
  optimizer = optax.adam(c.local_metric.learning_rate)
  tables = pairs_lib.build_pair_tables(ds, np.unique(ds.traj_id),
                                       c.local_metric.max_k)
  data = lm.PairData.from_tables(ds.obs, tables)
  state = lm.init_state(params, optimizer)
  steps = s.image_lm_steps_per_call
  chunk = lm.make_train_chunk(metric, optimizer, s.image_lm_batch, steps,
                              s.seed, stepwise=True)
  first, steady, compile_s, state = stages.time_chunks(
      chunk, state, (data,), s.repeats)
  done = (1 + max(s.repeats, 1)) * steps
  for _ in range(max(s.image_lm_train_steps - done, 0) // steps):
    state, _ = chunk(state, data)
  ctx.metric_params = jax.block_until_ready(state.params)
  image_flops = encoder.flops_per_image(ds.obs.shape[1])
  per_step = 3 * 2 * image_flops * s.image_lm_batch
  steps_per_s = steps / steady
  return dict(
      name="local_metric_train_step_image", batch=s.image_lm_batch,
      steps_per_call=steps, stepwise=True, steps_per_s=steps_per_s,
      encoder_flops_per_image=image_flops, flops_per_step=per_step,
      achieved_gflops=steps_per_s * per_step / 1e9,
      flops_note=(
          f"ConvEncoder.flops_per_image() = {image_flops} (convs and dense "
          f"layers, 2 FLOPs per multiply-add) x 2 images per pair x batch "
          f"{s.image_lm_batch} x 3 (forward + backward) = {per_step} per "
          "step; space-to-depth, the L2 distance, pair sampling, the loss "
          "and Adam not counted"),
      **stages.timing_fields(first, steady, compile_s, s.repeats))


def bench_image_search(ctx: stages.Context) -> Entry:
  """Times the siamese all-pairs search over all n images; keeps the graph.

  One call encodes every image, then scores all n^2 embedding distances and
  keeps the top K per row (`neighbors.search_neighbors`).
  """
  s, ds = ctx.settings, ctx.dataset
  first, steady, compile_s = stages.timed_search(ctx)
  n = ds.num_frames
  image_flops = _siamese(ctx).encoder.flops_per_image(ds.obs.shape[1])
  pair_flops = ctx.metric.pair_flops(ctx.metric_params)
  per_call = n * image_flops + n * n * pair_flops
  summary = graph_lib.summary(ctx.graph, ds.traj_id)
  return dict(
      name="image_neighbor_search", n=n, num_neighbors=s.num_neighbors,
      radius=s.radius, seconds=steady, pairs_per_s=n * n / steady,
      encoder_flops_per_image=image_flops, pair_flops=pair_flops,
      flops_per_call=per_call, achieved_gflops=per_call / steady / 1e9,
      flops_note=(
          f"encoder FLOPs for the n = {n} images (ConvEncoder."
          f"flops_per_image() = {image_flops} each) + metric.pair_flops = "
          f"3 x latent = {pair_flops} per embedding distance x n^2 pairs; "
          "encode_all pads the images to whole chunks and the keys to whole "
          "blocks, and that padding's work, the top-k and the host copies "
          "are not counted but are inside the timed call"),
      graph_edges=summary["edges"], graph_mean_degree=summary["mean_degree"],
      **stages.timing_fields(first, steady, compile_s, s.allpairs_repeats))


def bench_plan2vec_image(ctx: stages.Context) -> Entry:
  """Times the Plan2Vec chunk on the image graph, Phi over conv features."""
  s, ds, c = ctx.settings, ctx.dataset, ctx.config
  inputs = models.phi_inputs(c, ctx.metric, ctx.metric_params, ds.obs)
  net, params = models.build_embedding(c, inputs, s.seed)
  optimizer = optax.adam(1e-3)
  # refresh_every=1 (the config's default) is what the FLOP count assumes.
  chunk = p2v.make_train_chunk(
      net, optimizer, uniform_batch=s.p2v_uniform_batch,
      rollout_agents=s.p2v_rollout_agents,
      rollout_horizon=s.p2v_rollout_horizon, epsilon=c.plan2vec.epsilon,
      her_fraction=c.plan2vec.her_fraction,
      target_tau=c.plan2vec.target_tau, steps_per_call=s.p2v_steps_per_call,
      refresh_every=1, seed=s.seed, huber_delta=c.plan2vec.huber_delta)
  state = p2v.init_state(params, optimizer)
  first, steady, compile_s, state = stages.time_chunks(
      chunk, state, (jnp.asarray(inputs), ctx.graph), s.repeats)
  n, k = ctx.graph.idx.shape
  forward = stages.embedding_forward_flops(net, state.params)
  latent = int(c.plan2vec.latent)
  batch, distances, per_call = stages.plan2vec_call_flops(s, forward,
                                                          latent, n, k)
  calls_per_s = 1.0 / steady
  return dict(
      name="plan2vec_update_image", n=n, batch=batch,
      steps_per_call=s.p2v_steps_per_call,
      steps_per_s=s.p2v_steps_per_call * calls_per_s,
      input_features=int(inputs.shape[1]), latent=latent,
      flops_per_call=per_call, achieved_gflops=calls_per_s * per_call / 1e9,
      flops_note=(
          "no convolution runs in this update: the conv encoder is the "
          "frozen local-metric trunk, its features of the n images are "
          f"computed once ({inputs.shape[1]} per image) and Phi is the MLP "
          f"head {tuple(c.plan2vec.hidden)} -> {latent} over them. "
          f"Approximate: Phi forward = {forward} matmul FLOPs per node "
          f"(2*in*out per Linear); per step one target forward over all "
          f"{n} nodes, plus forward + backward ~ 3 x forward on x and g "
          f"for {batch} pairs, plus 3 * latent FLOPs for each of the "
          f"{distances} neighbour distances; gathers, Adam and the target "
          "update not counted"),
      **stages.timing_fields(first, steady, compile_s, s.repeats))


def check_image_inputs(image_dataset: Any, image_config: Any,
                         render_timing: dict[str, Any] | None
                         ) -> dict[str, Any]:
  """Checks the image inputs of `run_all`; returns the render timing."""
  if not image_dataset.is_image:
    raise ValueError("image_dataset must hold uint8 image frames")
  if image_config is None:
    raise ValueError("image_dataset needs image_config (a navigation image "
                     "config: its local_metric and plan2vec sections)")
  if image_config.local_metric.arch != "siamese":
    raise ValueError("the image benchmark needs local_metric.arch="
                     f"'siamese', got {image_config.local_metric.arch!r}")
  if render_timing is None:
    render_timing = render_timing_from_meta(image_dataset.meta,
                                            image_dataset.num_frames)
  return render_timing


def image_entries(settings: stages.Settings, image_dataset: Any,
                  image_config: Any, render_timing: dict[str, Any]
                  ) -> Iterator[Entry]:
  """Yields the IMAGE_NAMES entries in order, each as soon as it is done.

  Args:
    settings: what to run (n is the dataset's).
    image_dataset: TrajectoryDataset of uint8 [N, S, S] frames.
    image_config: a navigation image config (experiments/configs/nav.py,
      `<layout>_image`): its local_metric (siamese) and plan2vec sections
      pick the networks, as models.* do for a pipeline run.
    render_timing: the dict `bench_render` takes.
  """
  ctx = stages.Context(settings, dataset=image_dataset, config=image_config)
  yield bench_render(render_timing)
  yield bench_local_metric_train_image(ctx)
  yield bench_image_search(ctx)
  yield bench_plan2vec_image(ctx)
