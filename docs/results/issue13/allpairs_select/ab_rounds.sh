#!/usr/bin/env bash
# Two interleaved rounds of ab_search.py in OLD and NEW, then a bit-for-bit
# comparison of their neighbours.  bash ab_rounds.sh OLD NEW WORKDIR OUT_DIR
set -euo pipefail
old=$1 new=$2 work=$3 out=$4
here=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$out"
for round in 1 2; do
  for side in old new; do
    tree=${!side}
    P2V_COMPILE_CACHE=off "$tree/.venv/bin/python" "$here/ab_search.py" "$tree" "$work" \
        "$out/$side.npz" 3 2>/dev/null | tail -1
  done
done
"$new/.venv/bin/python" -c "
import numpy as np
a, b = np.load('$out/old.npz'), np.load('$out/new.npz')
print('identical:', {k: bool(np.array_equal(a[k], b[k])) for k in a.files})"
