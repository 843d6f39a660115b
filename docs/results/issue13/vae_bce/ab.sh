#!/bin/bash
# Alternating rounds of ab.py; writes one JSON line per run to $1.
set -euo pipefail
out=$1; rounds=${2:-5}; steps=${3:-300}
: > "$out.tmp"
for r in $(seq "$rounds"); do
  for v in optax custom; do
    .venv/bin/python docs/results/issue13/vae_bce/ab.py "$v" "$steps" >> "$out.tmp"
  done
done
mv "$out.tmp" "$out"
