#!/usr/bin/env bash
# Seeds for the `policy` fuzz target: small policies of the project's models
# in all three encodings, in fuzz/corpus/policy (not committed).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q
out=fuzz/corpus/policy
mkdir -p "$out"
bin=target/release/sperseus
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$bin" solve -q spudd_models/machine.spudd -o "$tmp/machine.ron"
"$bin" solve -q spudd_models/tiger.sp -o "$tmp/tiger.ron" --iterations 10
"$bin" solve -q spudd_models/tiger.sp -o "$tmp/tiger-h3.ron" --horizon 3
"$bin" solve -q spudd_models/patrol-ir.sp -o "$tmp/patrol.ron" --iterations 5
for f in "$tmp"/*.ron; do
    n=$(basename "$f" .ron)
    cp "$f" "$out/$n.ron"
    "$bin" policy convert "$f" "$out/$n.bin"
    "$bin" policy convert "$f" "$out/$n.zst"
done
ls -l "$out"
