"""Compiler options for the training steps that may run convolutions.

XLA:CPU in jaxlib 0.10.2 hands dots, reductions and convolutions to YNNPACK
by default (the DebugOptions field `xla_cpu_experimental_ynn_fusion_type`).
For this project's conv nets (3x3 convolutions of 16-128 channels on 4x4 to
16x16 maps, batches of 64-1 024) XLA's own Eigen convolutions are faster,
the weight gradients most of all: the image local metric's step takes about
half the time and the image VAE's about 0.7 (RESULTS.md, "Convolutions off
YNNPACK").

`CONV_PROGRAMS` keeps the default list without convolutions, so a program
with no convolution compiles to the same HLO, hence the same bits, with or
without it (tests/test_xla_options.py checks both halves). The training
steps use it (`training.StepwiseChunk`, the scanned chunks of the local
metric, the VAE and Plan2Vec):

  jax.jit(step, compiler_options=xla_options.conv_compiler_options())

Encoding and scoring frames (the neighbour search, evaluation, the agent)
keep the default. Eigen's result for one frame can depend on the batch it
is in (measured: the last frame of a 1 000-frame chunk differed from the
same frame at the end of a 2 000-frame chunk by 9e-8), and a process
encodes only its own rows, so a two-process run would no longer equal one
process. A training step's per-device shapes are the same in both.
`conv_compiler_options()` gives the option on CPU only (call it once the
backend is up, as a training step's builder does), so another backend never
sees an XLA:CPU field.
"""

from __future__ import annotations

import types

import jax

# jaxlib 0.10.2's default list, less LIBRARY_FUSION_TYPE_INDIVIDUAL_CONVOLUTION
# (compiler_options takes whole lists, not XLA_FLAGS' +/- edits)
YNN_FUSIONS_WITHOUT_CONVOLUTION = (
    "LIBRARY_FUSION_TYPE_INDIVIDUAL_DOT,LIBRARY_FUSION_TYPE_REDUCE")

CONV_PROGRAMS = types.MappingProxyType({
    "xla_cpu_experimental_ynn_fusion_type": YNN_FUSIONS_WITHOUT_CONVOLUTION,
})


def conv_compiler_options() -> dict[str, str]:
  """`CONV_PROGRAMS` on the CPU backend, {} on any other."""
  return dict(CONV_PROGRAMS) if jax.default_backend() == "cpu" else {}
