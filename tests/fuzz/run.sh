#!/usr/bin/env bash
# Runs every libFuzzer target in BUILD/fuzz for SECONDS each; fails on any crash.
set -euo pipefail
build=${1:?build dir}
secs=${2:-60}
status=0
for f in "$build"/fuzz/fuzz_*; do
  [ -x "$f" ] || continue
  name=$(basename "$f")
  corpus="$build/fuzz-corpus/$name"
  mkdir -p "$corpus"
  echo "fuzz: $name for ${secs}s"
  if ! "$f" -max_total_time="$secs" -max_len=4096 -print_final_stats=1 "$corpus" > "$build/fuzz-$name.log" 2>&1; then
    echo "fuzz: $name FAILED, see $build/fuzz-$name.log"; tail -30 "$build/fuzz-$name.log"; status=1
  else
    grep -E "stat::number_of_executed_units|Done" "$build/fuzz-$name.log" | tail -2
  fi
done
exit $status
