"""Which networks a config asks for: local metrics and Phi, by input kind.

State input: a concatenating pair MLP as the local metric, an MLP as Phi.
Image input: a conv local metric (siamese, or channel-stacked), and Phi an
MLP head over the siamese metric's frozen conv encoder (config
`plan2vec.input = "local_metric_features"`, the default): the conv trunk is
trained by the contrastive loss, the head by value iteration, so a
value-iteration step costs no convolution and the target embeddings of all
nodes can be re-cached every step. `plan2vec.input = "pixels"` is the
paper's own architecture instead: Phi a conv net of its own (the local
metric's encoder shape, fresh weights) trained end to end by value
iteration on the frames; each refresh of the target embeddings then runs
the conv net over every node, so set `plan2vec.refresh_every` (and
`steps_per_call`, a multiple of it) above 1.
"""

from __future__ import annotations

import numpy as np

from p2v_jax import local_metric as lm_lib
from p2v_jax import neighbors as nbr_lib
from p2v_jax import nets


def build_local_metric(config, obs: np.ndarray, seed: int):
  """(LocalMetric, params) for `obs` [N, D] states or [N, H, W] images."""
  c = config.local_metric
  if obs.ndim == 2:
    mean, std = obs.mean(0), obs.std(0)
    net, params = nets.init_network(
        lambda rngs: nets.StatePairMetric(
            obs.shape[1], mean, std, embed=c.embed, hidden=tuple(c.hidden),
            rngs=rngs), seed)
    return lm_lib.LocalMetric(net, c.loss), params
  image_size = obs.shape[1]
  in_channels = 1 if obs.ndim == 3 else obs.shape[-1]
  encoder_kw = dict(block=c.conv_block, channels=tuple(c.conv_channels),
                    dense=c.conv_dense, image_size=image_size)
  if c.arch == "siamese":
    make = lambda rngs: nets.SiameseMetric(
        latent=c.conv_latent, in_channels=in_channels, rngs=rngs,
        **encoder_kw)
  elif c.arch == "stacked":
    if in_channels != 1:
      raise ValueError("the stacked local metric takes grey images")
    make = lambda rngs: nets.StackedConvMetric(rngs=rngs, **encoder_kw)
  else:
    raise ValueError(f"local_metric.arch must be 'siamese' or 'stacked', "
                     f"got {c.arch!r}")
  net, params = nets.init_network(make, seed)
  return lm_lib.LocalMetric(net, c.loss), params


def phi_inputs(config, metric: lm_lib.LocalMetric, lm_params,
               obs: np.ndarray) -> np.ndarray:
  """What Phi reads: the states themselves (float32 [N, D]), the local
  metric's conv features of the images (float32 [N, F]), or with
  `plan2vec.input = "pixels"` the images themselves (uint8 [N, H, W(, C)])."""
  if obs.ndim == 2:
    return obs
  if config.plan2vec.input == "pixels":
    return obs
  if config.plan2vec.input != "local_metric_features":
    raise ValueError(f"plan2vec.input={config.plan2vec.input!r} is not "
                     "supported for images (use 'local_metric_features' or "
                     "'pixels')")
  if not isinstance(metric.net.bind(lm_params), nets.SiameseMetric):
    raise ValueError(  # noqa: TRY004  a config error, reported as one
        "plan2vec.input='local_metric_features' needs the "
                     "siamese local metric (local_metric.arch='siamese')")
  features, _ = nbr_lib.encode_all(metric, lm_params, obs)
  return np.asarray(features, np.float32)


def build_embedding(config, inputs: np.ndarray, seed: int):
  """(Network, params) of Phi over `inputs` from `phi_inputs`: an MLP over
  [N, F] features, or a conv net over uint8 [N, H, W(, C)] images."""
  c = config.plan2vec
  if inputs.ndim > 2:
    lm = config.local_metric
    return nets.init_network(
        lambda rngs: nets.ConvEncoder(
            1 if inputs.ndim == 3 else inputs.shape[-1],
            block=lm.conv_block, channels=tuple(lm.conv_channels),
            dense=lm.conv_dense, latent=c.latent, image_size=inputs.shape[1],
            rngs=rngs), seed)
  mean, std = inputs.mean(0), inputs.std(0)
  return nets.init_network(
      lambda rngs: nets.StateEmbedding(
          inputs.shape[1], mean, std, hidden=tuple(c.hidden),
          latent=c.latent, fourier_octaves=c.fourier_octaves, rngs=rngs),
      seed)

