#!/usr/bin/env bash
# Long fuzz runs (not CI): fuzz/run.sh TARGET SECONDS [libFuzzer options...]
#
# Builds the target with cargo-fuzz (nightly; `cargo +nightly install cargo-fuzz`),
# makes the seed corpora first if fuzz/corpus/TARGET is missing (fuzz/seeds.sh),
# and runs one process (libFuzzer's default, like -jobs=1, without its
# fork-and-log machinery) for SECONDS, with a 10 s
# timeout per input and a 2 GiB memory limit. New inputs go to
# fuzz/corpus/TARGET, crashes to fuzz/artifacts/TARGET (both git-ignored); the
# log is fuzz/logs/TARGET.log, and its last `#N` line is the execution count:
#     grep -E '^#[0-9]+' fuzz/logs/TARGET.log | tail -1
# A crash input becomes a regression test: copy it to tests/fuzz_regressions/
# (see fuzz_regressions in tests/policy_binary.rs and tests/limits.rs) once the library is fixed.
# Targets: parse model_sp model_pomdp model_pomdpx policy run_json.
set -euo pipefail
[ $# -ge 2 ] || { sed -n '2,13p' "$0"; exit 2; }
target=$1 seconds=$2
shift 2
cd "$(dirname "$0")"
[ -d "corpus/$target" ] || ./seeds.sh
mkdir -p logs "artifacts/$target"
cargo +nightly fuzz build -O "$target"
# (-fork=1 would survive crashes and go on, but counts executions per child.)
cargo +nightly fuzz run -O "$target" "corpus/$target" -- \
    -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 \
    -artifact_prefix="artifacts/$target/" -print_final_stats=1 "$@" \
    >"logs/$target.log" 2>&1 || echo "$target: libFuzzer stopped with a finding (see the log)"
grep -E '^#[0-9]+' "logs/$target.log" | tail -1 || true
grep -E 'panicked|SUMMARY|Test unit written' "logs/$target.log" || true
echo "executions: $(grep -E '^stat::number_of_executed_units' "logs/$target.log" | awk '{print $2}')"
