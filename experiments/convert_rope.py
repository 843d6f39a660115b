r"""Converts the real rope data into our dataset .npz (TrajectoryDataset).

  python -m experiments.convert_rope --src=FILE_OR_DIR --out=FILE.npz \
      [--layout=release|legacy_npy] [--allow_pickle] [--image_size=64]

--layout=release: a folder of run folders (images plus actions.npy);
--layout=legacy_npy: the original Plan2Vec repack, a pickled object array of
uint8 [T, 64, 64, 1] trajectories (--allow_pickle says you trust it). Without
--layout, a folder is read as a release and a file as legacy_npy. See
p2v_jax.data.rope. The .npz is written atomically and only when the input
loaded; on bad input the binary prints one line naming the file, writes
nothing and exits 1.
"""

import sys

from absl import app
from absl import flags

from p2v_jax.data import rope

_SRC = flags.DEFINE_string("src", None, "Release folder or legacy .npy.")
_OUT = flags.DEFINE_string("out", None, "Output .npz path.")
_LAYOUT = flags.DEFINE_enum("layout", None, list(rope.LAYOUTS),
                            "Input layout (default: folder -> release, "
                            "file -> legacy_npy).")
_ALLOW_PICKLE = flags.DEFINE_bool(
    "allow_pickle", False, "Unpickle a legacy object array (only for files "
    "you trust: unpickling can run arbitrary code).")
_IMAGE_SIZE = flags.DEFINE_integer("image_size", 64,
                                   "Frame side for --layout=release.")
flags.mark_flags_as_required(["src", "out"])


def main(argv):
  if len(argv) > 1:
    raise app.UsageError(f"unexpected arguments: {argv[1:]}")
  try:
    dataset = rope.convert(_SRC.value, _OUT.value, layout=_LAYOUT.value,
                           allow_pickle=_ALLOW_PICKLE.value,
                           image_size=_IMAGE_SIZE.value)
  except ValueError as e:  # DataError is a ValueError.
    print(f"error: {' '.join(str(e).split())}", file=sys.stderr)
    return 1
  except OSError as e:
    print(f"error: {_OUT.value}: cannot write the dataset "
          f"({type(e).__name__}: {e.strerror or e})", file=sys.stderr)
    return 1
  n_traj = len(set(dataset.traj_id.tolist()))
  print(f"wrote {_OUT.value}: {dataset.num_frames} frames "
        f"{dataset.obs.shape[1:]} in {n_traj} trajectories "
        f"({dataset.meta['source']})")
  return 0


if __name__ == "__main__":
  app.run(main)
