"""Files on disk: atomic writes, finished results reused, where a result
came from, and the persistent compilation cache.

Every file the library writes goes through `atomic_write`: it is written
under a unique temporary name in the destination folder and renamed into
place, so a reader never sees half a file, a crash leaves the previous
version, and two jobs writing the same path cannot collide on a shared
temporary name. In a multi-process run only process 0 writes
(p2v_jax/distributed.py); the other processes' writes are dropped.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
import contextlib
import json
import os
import shutil
import struct
import subprocess
import tempfile
import zipfile
from typing import Any, IO

import numpy as np

from p2v_jax import distributed

COMPILE_CACHE_ENV = "P2V_COMPILE_CACHE"


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w") -> Iterator[IO]:
  """Opens a unique temporary file beside `path`; renames it onto `path`
  when the block ends without an exception, removes it otherwise.

  The parent folder is created if needed; the file gets ordinary
  permissions (those of the file it replaces, if any; else 0644).
  """
  if mode not in ("w", "wb"):
    raise ValueError(f"atomic_write mode must be 'w' or 'wb', got {mode!r}")
  path = os.fspath(path)
  if not distributed.is_writer():
    # a multi-process run: process 0 writes; the others' copies go to an
    # unnamed temporary file (seekable, as zip writers need) and are dropped
    with tempfile.TemporaryFile(mode + "+") as f:
      yield f
    return
  folder = os.path.dirname(os.path.abspath(path))
  os.makedirs(folder, exist_ok=True)
  fd, tmp = tempfile.mkstemp(dir=folder,
                             prefix=f".{os.path.basename(path)}.tmp-")
  try:
    with os.fdopen(fd, mode) as f:
      yield f
    try:
      perms = os.stat(path).st_mode & 0o777
    except OSError:
      perms = 0o644
    os.chmod(tmp, perms)
    os.replace(tmp, path)
  except BaseException:
    with contextlib.suppress(OSError):
      os.unlink(tmp)
    raise


def write_text(path: str | os.PathLike, text: str) -> None:
  with atomic_write(path) as f:
    f.write(text)


def write_json(path: str | os.PathLike, value: Any, **dump_kw: Any) -> None:
  """JSON of `value` (indent 2 unless given), atomically."""
  dump_kw.setdefault("indent", 2)
  write_text(path, json.dumps(value, **dump_kw) + "\n")


def read_json(path: str | os.PathLike) -> Any:
  with open(path) as f:
    return json.load(f)


def save_npy(path: str | os.PathLike, array: np.ndarray) -> None:
  with atomic_write(path, "wb") as f:
    np.save(f, array)


def savez(path: str | os.PathLike, **arrays: np.ndarray) -> None:
  with atomic_write(path, "wb") as f:
    np.savez(f, **arrays)


def npz_memmap(path: str | os.PathLike, name: str) -> np.memmap | None:
  """A read-only memory map of the array `name` in the .npz at `path`, or
  None where it cannot be mapped (absent, compressed, or of object dtype).

  `np.savez` stores each array uncompressed, as a .npy file inside the zip
  archive, so its bytes lie at one offset of the archive: mapping them lets
  a reader touch only the rows it indexes (each process of a multi-process
  run reads its own rows of the frames, not the whole file)."""
  path = os.fspath(path)
  with zipfile.ZipFile(path) as archive:
    try:
      info = archive.getinfo(name + ".npy")
    except KeyError:
      return None
  if info.compress_type != zipfile.ZIP_STORED:
    return None
  with open(path, "rb") as f:
    f.seek(info.header_offset)
    local = f.read(30)  # the member's local header; its name and extra follow
    if len(local) < 30 or local[:4] != b"PK\x03\x04":
      raise ValueError(f"{path}: member {name}.npy has no local zip header")
    name_len, extra_len = struct.unpack("<HH", local[26:30])
    f.seek(info.header_offset + 30 + name_len + extra_len)
    version = np.lib.format.read_magic(f)
    read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                   else np.lib.format.read_array_header_2_0)
    shape, fortran, dtype = read_header(f)
    offset = f.tell()
  if dtype.hasobject:
    return None
  return np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape,
                   order="F" if fortran else "C")


def mapped_bytes(path: str | os.PathLike) -> int:
  """Bytes of `path`'s memory maps resident in this process (the pages it
  has touched), from /proc/self/smaps; 0 where that is not available."""
  target = os.path.realpath(path)
  total, inside = 0, False
  try:
    with open("/proc/self/smaps", encoding="utf-8") as f:
      for line in f:
        head = line.split()
        if head and "-" in head[0] and len(head) >= 5:
          inside = len(head) >= 6 and head[5] == target
        elif inside and head and head[0] == "Rss:":
          total += int(head[1]) * 1024
  except OSError:
    return 0
  return total


def reuse_or_run(path: str | os.PathLike, run: Callable[[], Any],
                 is_current: Callable[[Any], bool] | None = None,
                 write: bool = True) -> Any:
  """The JSON result at `path` if it exists (and `is_current(result)`
  accepts it), else `run()`, written to `path` atomically (unless `write`
  is False: `run` writes it itself, as a pipeline run writes its
  results.json) and returned."""
  if os.path.exists(path):
    result = read_json(path)
    if is_current is None or is_current(result):
      return result
  result = run()
  if write:
    write_json(path, result)
  return result


def git_commit(root: str | os.PathLike | None = None) -> dict[str, Any]:
  """{"commit": sha or None, "dirty": bool or None} of the checkout that
  holds this package (None where it is not a git checkout)."""
  root = root or os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

  def git(*args: str) -> str | None:
    try:
      out = subprocess.run(["git", "-C", os.fspath(root), *args],
                           capture_output=True, text=True, timeout=10,
                           check=True)
    except (OSError, subprocess.SubprocessError):
      return None
    return out.stdout.strip()

  sha = git("rev-parse", "HEAD")
  if not sha:
    return {"commit": None, "dirty": None}
  status = git("status", "--porcelain", "--untracked-files=no")
  return {"commit": sha, "dirty": None if status is None else bool(status)}


def package_versions() -> dict[str, str]:
  """Versions of the packages a result depends on ("not installed" for
  one that is absent). ogbench and gymnasium are here because a dataset
  generated by OGBench's recipe depends on them."""
  import importlib.metadata  # pylint: disable=import-outside-toplevel
  out = {}
  for name in ("jax", "jaxlib", "flax", "optax", "mujoco", "numpy", "scipy",
               "ogbench", "gymnasium"):
    try:
      out[name] = importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
      out[name] = "not installed"
  return out


# A generator's own timings, which it writes into a dataset's `meta` beside
# what the data is (data_gen.navigation, data_gen.rope): they change with
# the machine's load on every generation of the same arrays, so the content
# hash leaves them out.
MEASURED_META_KEYS = frozenset({"physics_s", "physics_steps_per_s",
                                "render_s", "render_fps", "render_setup_s"})
# Where a generator read its inputs (data_gen.navigation's layout file, an
# absolute path): the same arrays generated from another checkout. The
# layout itself is hashed (its walls are in `meta`).
LOCATION_META_KEYS = frozenset({"layout_source"})


def _meta_digest_bytes(member: IO[bytes]) -> bytes | None:
  """A JSON `meta` member as canonical bytes without MEASURED_META_KEYS and
  LOCATION_META_KEYS; None if it is no JSON object (then its raw bytes are
  hashed)."""
  try:
    value = np.lib.format.read_array(member, allow_pickle=False)
    meta = json.loads(str(value[()]))
  except (ValueError, TypeError):
    return None
  if not isinstance(meta, dict):
    return None
  left_out = MEASURED_META_KEYS | LOCATION_META_KEYS
  kept = {k: v for k, v in meta.items() if k not in left_out}
  return json.dumps(kept, sort_keys=True).encode()


def npz_content_sha256(path: str | os.PathLike) -> str:
  """sha256 (hex) of what an `.npz` holds: each member's name and its
  uncompressed `.npy` bytes, members in name order, streamed in 1 MiB
  blocks. Not the zip file's hash: a compressed and a plain save of the
  same arrays (or two zlib builds compressing them) differ in their bytes
  and hash the same here. A JSON `meta` member is hashed as its canonical
  JSON without the generator's timings and the path of its layout file
  (MEASURED_META_KEYS, LOCATION_META_KEYS), so two generations of the same
  arrays, in any checkout, hash the same. Raises DataError naming
  a file that is not a zip archive."""
  import hashlib  # pylint: disable=import-outside-toplevel
  from p2v_jax.data.dataset import DataError  # pylint: disable=import-outside-toplevel
  digest = hashlib.sha256()
  try:
    with zipfile.ZipFile(path) as archive:
      for name in sorted(archive.namelist()):
        digest.update(name.encode() + b"\0")
        if name == "meta.npy":
          with archive.open(name) as member:
            canonical = _meta_digest_bytes(member)
          if canonical is not None:
            digest.update(canonical)
            continue
        with archive.open(name) as member:
          for block in iter(lambda: member.read(1 << 20), b""):
            digest.update(block)
  except (zipfile.BadZipFile, OSError) as e:
    raise DataError(f"{os.fspath(path)}: cannot hash as .npz ({e})") from e
  return digest.hexdigest()


def config_dict(config: Any) -> dict[str, Any]:
  """`config` (a ConfigDict or a mapping) as the plain dict its JSON reads
  back as: tuples become lists, so it compares equal to a stored copy."""
  if hasattr(config, "to_json_best_effort"):
    return json.loads(config.to_json_best_effort(sort_keys=True))
  return json.loads(json.dumps(config, sort_keys=True, default=str))


def provenance(config: Any) -> dict[str, Any]:
  """Where a result came from: {"commit", "dirty", "config", "versions"}
  (the git checkout, the full config as a dict, package versions)."""
  return dict(git_commit(), config=config_dict(config),
              versions=package_versions())


def _flat(value: Any, prefix: str = "") -> dict[str, Any]:
  if not isinstance(value, dict):
    return {prefix: value}
  out = {}
  for k, v in value.items():
    out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
  return out


def provenance_differences(found: dict[str, Any], config: Any,
                           commit: str | None) -> list[str]:
  """What makes a stored result `found` stale against `config` and the
  checkout at `commit`: empty when its "commit" and "config" match; a
  result with no "commit" key (written before provenance was recorded)
  differs, one whose commit is None (not made in a git checkout) matches
  only a None `commit`.
  """
  out = []
  if "commit" not in found:
    out.append("no commit recorded")
  elif found["commit"] != commit:
    out.append(f"commit {str(found['commit'])[:12]} != {str(commit)[:12]}")
  if "config" not in found:
    out.append("no config recorded")
  else:
    old, new = _flat(found["config"]), _flat(config_dict(config))
    keys = sorted(k for k in set(old) | set(new) if old.get(k, KeyError)
                  != new.get(k, KeyError))
    if keys:
      shown = ", ".join(keys[:5]) + (f" (+{len(keys) - 5} more)"
                                     if len(keys) > 5 else "")
      out.append(f"config differs in {shown}")
  return out


def default_compile_cache_dir() -> str:
  """$P2V_COMPILE_CACHE if set, else <user cache dir>/p2v_jax/jax_cache."""
  if os.environ.get(COMPILE_CACHE_ENV):
    return os.environ[COMPILE_CACHE_ENV]
  base = os.environ.get("XDG_CACHE_HOME") or os.path.join(
      os.path.expanduser("~"), ".cache")
  return os.path.join(base, "p2v_jax", "jax_cache")


def enable_compile_cache(path: str | None = None) -> str | None:
  """Turns on JAX's persistent compilation cache in `path` (default:
  `default_compile_cache_dir()`); "off" (or $P2V_COMPILE_CACHE=off) leaves
  it off. Every compile is cached, however fast, so a second run of a
  config compiles nothing it compiled before. Returns the folder used."""
  import jax  # pylint: disable=import-outside-toplevel
  path = path or default_compile_cache_dir()
  if path == "off":
    return None
  os.makedirs(path, exist_ok=True)
  jax.config.update("jax_compilation_cache_dir", path)
  jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
  jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
  return path


def share_files(src_dir: str, dst_dir: str, names: tuple[str, ...],
                trees: tuple[str, ...] = ()) -> None:
  """Puts SRC_DIR's files `names` (those that exist) into DST_DIR as hard
  links (copies where the file system refuses), and copies its folders
  `trees`; what DST_DIR already has is left alone."""
  os.makedirs(dst_dir, exist_ok=True)
  for name in names:
    src, dst = os.path.join(src_dir, name), os.path.join(dst_dir, name)
    if os.path.exists(src) and not os.path.exists(dst):
      try:
        os.link(src, dst)
      except OSError:
        shutil.copy2(src, dst)
  for name in trees:
    dst = os.path.join(dst_dir, name)
    if not os.path.exists(dst):
      shutil.copytree(os.path.join(src_dir, name), dst)
