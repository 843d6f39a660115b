"""Writing StreetLearn folders: the plain layout's panoramas.csv, and the
converter from the original (geyang/streetlearn) layout to the plain one.
A folder written here appears only when complete (staged_folder).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
import contextlib
import csv
import json
import math
import os
import shutil
import tempfile

import numpy as np

from p2v_jax.data.dataset import DataError
from p2v_jax.data.streetlearn_files import (CSV_COLUMNS, TRAJ_COLUMNS,
                                            decode_panorama, open_source)


@contextlib.contextmanager
def staged_folder(out: str | os.PathLike,
                  overwrite: bool = False) -> Iterator[str]:
  """Yields a temporary folder beside `out`, renamed to `out` on success.

  On an exception the temporary folder (and any parent folders made for
  it) are removed, so nothing is left behind.

  Raises:
    DataError: `out` exists and overwrite is False.
  """
  out = os.path.abspath(os.fspath(out))
  if os.path.lexists(out) and not overwrite:
    raise DataError(f"{out}: already exists (pass overwrite to replace it)")
  made, parent = [], os.path.dirname(out)
  while not os.path.isdir(parent):
    made.append(parent)
    parent = os.path.dirname(parent)
  for folder in reversed(made):
    os.mkdir(folder)
  tmp = tempfile.mkdtemp(dir=os.path.dirname(out),
                         prefix=f".{os.path.basename(out)}.tmp-")
  try:
    yield tmp
    old = None
    if os.path.lexists(out):
      old = tempfile.mkdtemp(dir=os.path.dirname(out),
                             prefix=f".{os.path.basename(out)}.old-")
      os.rmdir(old)
      os.rename(out, old)
    os.rename(tmp, out)
    if old is not None:
      shutil.rmtree(old, ignore_errors=True)
  except BaseException:
    shutil.rmtree(tmp, ignore_errors=True)
    for folder in made:
      with contextlib.suppress(OSError):
        os.rmdir(folder)
    raise


def write_panoramas_csv(path: str, ids, lat, lng, heading) -> None:
  """The panoramas.csv of the plain layout (heading NaN -> empty).

  Coordinates are written with repr, which reads back bit for bit.
  """
  with open(path, "w", newline="", encoding="utf-8") as f:
    writer = csv.writer(f, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for pid, a, b, h in zip(ids, lat, lng, heading):
      writer.writerow([pid, repr(float(a)), repr(float(b)),
                       "" if math.isnan(h) else f"{h:.6g}"])


def convert_to_plain(src: str | os.PathLike, out: str | os.PathLike, *,
                     allow_pickle: bool = False, overwrite: bool = False,
                     progress: Callable[[int, int], None] | None = None
                     ) -> int:
  """Converts a geyang/streetlearn folder into the plain layout.

  Every JPEG is decoded once to check it; the bytes are copied unchanged.
  Panorama k of coords.npy gets id "k". The output appears only when
  complete (staged_folder).

  Returns:
    The number of panoramas written.

  Raises:
    DataError: bad input (nothing is written) or `out` exists.
  """
  source = open_source(src, allow_pickle=allow_pickle)
  if source.layout != "npy":
    raise DataError(f"{source.root}: already in the plain layout "
                    "(panoramas.csv)")
  count = len(source.ids)
  with staged_folder(out, overwrite=overwrite) as tmp:
    os.mkdir(os.path.join(tmp, "images"))
    for done, (k, data, where) in enumerate(source.jpegs(np.arange(count))):
      decode_panorama(data, where, 8)
      with open(os.path.join(tmp, "images", f"{source.ids[k]}.jpg"),
                "wb") as f:
        f.write(data)
      if progress is not None and ((done + 1) % 1000 == 0
                                   or done + 1 == count):
        progress(done + 1, count)
    write_panoramas_csv(os.path.join(tmp, "panoramas.csv"), source.ids,
                        source.lat, source.lng, source.heading)
    if source.trajectories is not None:
      with open(os.path.join(tmp, "trajectories.csv"), "w", newline="",
                encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(TRAJ_COLUMNS)
        for n, traj in enumerate(source.trajectories):
          for t, k in enumerate(traj):
            writer.writerow([n, t, source.ids[k]])
    with open(os.path.join(tmp, "meta.json"), "w", encoding="utf-8") as f:
      json.dump(dict(source="converted from the geyang/streetlearn layout",
                     src=os.path.abspath(source.root), view=source.view,
                     n_panoramas=count), f, indent=1)
  return count
