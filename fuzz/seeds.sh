#!/usr/bin/env bash
# Seed corpora of the fuzz targets, in fuzz/corpus/TARGET (git-ignored; never
# commit them: some come from ../shared, which is not the project's):
#   policy        small policies of the project's models, in all three encodings
#   parse,
#   model_sp      the project's models and the SPUDD / Symbolic Perseus files of
#                 ../shared/models (at most 64 KiB each)
#   model_pomdp   .pomdp files of ../shared/flat-models and the project's models
#                 converted to .pomdp
#   model_pomdpx  .pomdpx files of ../shared/flat-models (at most 256 KiB)
#   run_json      a few `run --json` sessions (the first byte picks the model)
# ../shared is optional: without it the corpora hold the project's files only.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q
bin=target/release/sperseus
shared=../shared
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
c=fuzz/corpus
mkdir -p $c/policy $c/parse $c/model_sp $c/model_pomdp $c/model_pomdpx $c/run_json

# policy
"$bin" solve -q spudd_models/machine.spudd -o "$tmp/machine.ron"
"$bin" solve -q spudd_models/tiger.sp -o "$tmp/tiger.ron" --iterations 10
"$bin" solve -q spudd_models/tiger.sp -o "$tmp/tiger-h3.ron" --horizon 3
"$bin" solve -q spudd_models/patrol-ir.sp -o "$tmp/patrol.ron" --iterations 5
for f in "$tmp"/*.ron; do
    n=$(basename "$f" .ron)
    cp "$f" "$c/policy/$n.ron"
    "$bin" policy convert "$f" "$c/policy/$n.bin"
    "$bin" policy convert "$f" "$c/policy/$n.zst"
done

# a file under a name made of its path (unique, flat)
seed() { cp "$1" "$2/$(echo "$1" | tr '/' '_' | sed 's/^[._]*//')"; }

# parse, model_sp
for f in spudd_models/*.sp spudd_models/*.spudd; do
    seed "$f" $c/parse
    seed "$f" $c/model_sp
done
if [ -d "$shared/models" ]; then
    find "$shared/models" -type f -size -65k \
        \( -name '*.spudd' -o -name '*.sperseus' -o -name '*.txt' -o -name '*.dat' \
           -o -name '*.SPUDD' -o -name '*.ADD' \) ! -name 'MANIFEST*' |
        while read -r f; do
            seed "$f" $c/parse
            seed "$f" $c/model_sp
        done
fi

# model_pomdp
for m in tiger.sp patrol-ir.sp; do
    "$bin" convert "spudd_models/$m" "$c/model_pomdp/project_${m%.*}.pomdp" 2>/dev/null || true
done
if [ -d "$shared/flat-models" ]; then
    find "$shared/flat-models" -type f -size -65k -iname '*.pomdp' |
        while read -r f; do seed "$f" $c/model_pomdp; done
    find "$shared/flat-models" -type f -size -257k -iname '*.pomdpx' |
        while read -r f; do seed "$f" $c/model_pomdpx; done
fi

# run_json: byte 0 picks the model (0: tiger, 1: machine)
printf '\0{"cmd":"reset"}\n{"cmd":"observe","observation":{"growl":"hearLeft"}}\n{"cmd":"belief"}\n{"cmd":"act","action":"listen"}\n{"cmd":"observe","observation":{"growl":"hearRight"}}\n{"cmd":"reset","state":{"tiger":"left"}}\n{"cmd":"quit"}\n' \
    > $c/run_json/tiger
printf '\0{"cmd":"observe","observation":{"growl":"hearLeft"}}\nnot json\n{"cmd":"act","action":"nope"}\n{"cmd":"reset"}\n{"cmd":"observe","observation":{}}\n' \
    > $c/run_json/tiger-errors
printf '\1{"cmd":"reset"}\n{"cmd":"observe","state":{"wear":"worn","oiled":"no"}}\n{"cmd":"belief"}\n{"cmd":"reset","state":{"wear":"new","oiled":"yes"}}\n{"cmd":"observe","state":{"wear":"broken"}}\n' \
    > $c/run_json/machine
for t in policy parse model_sp model_pomdp model_pomdpx run_json; do
    echo "$t: $(ls $c/$t | wc -l) seeds"
done
