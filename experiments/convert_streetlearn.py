r"""Converts geyang/streetlearn data into the plain StreetLearn layout.

  python -m experiments.convert_streetlearn --src=DIR --out=DIR --allow_pickle

DIR (--src) holds coords.npy and view_<res>/chunk_XXXX.npy (pickled object
arrays: --allow_pickle says you trust them); --out gets panoramas.csv,
images/<id>.jpg (the JPEG bytes unchanged), trajectories.csv when
trajs.npy exists, and meta.json (see p2v_jax.data.streetlearn). Every JPEG
is decoded once to check it. The output folder appears only when complete;
on bad input the binary prints one line naming the file, writes nothing and
exits 1.
"""

import sys

from absl import app
from absl import flags

from p2v_jax.data import streetlearn

_SRC = flags.DEFINE_string("src", None, "geyang/streetlearn folder.")
_OUT = flags.DEFINE_string("out", None, "Output folder (must not exist).")
_ALLOW_PICKLE = flags.DEFINE_bool(
    "allow_pickle", False, "Unpickle the .npy object arrays (only for "
    "files you trust: unpickling can run arbitrary code).")
_OVERWRITE = flags.DEFINE_bool("overwrite", False,
                               "Replace --out when it exists.")
flags.mark_flags_as_required(["src", "out"])


def main(argv):
  if len(argv) > 1:
    raise app.UsageError(f"unexpected arguments: {argv[1:]}")

  def progress(done, total):
    print(f"checked and copied {done}/{total} panoramas", flush=True)

  try:
    count = streetlearn.convert_to_plain(
        _SRC.value, _OUT.value, allow_pickle=_ALLOW_PICKLE.value,
        overwrite=_OVERWRITE.value, progress=progress)
  except (streetlearn.DataError, OSError) as e:
    print(f"error: {' '.join(str(e).split())}", file=sys.stderr)
    return 1
  print(f"wrote {_OUT.value}: {count} panoramas")
  return 0


if __name__ == "__main__":
  app.run(main)
