#!/usr/bin/env bash
# Runs every libFuzzer target in BUILD/fuzz for SECONDS each, then the Python targets (hypothesis) for SECONDS in
# all; fails on any crash. Each target starts from its committed seeds (tests/fuzz/corpus/NAME, read only) and
# what earlier runs found (BUILD/fuzz-corpus/NAME), so a short run goes on from where the seeds reach.
set -euo pipefail
build=${1:?build dir}
secs=${2:-60}
here=$(cd "$(dirname "$0")" && pwd)
status=0
for f in "$build"/fuzz/fuzz_*; do
  [ -x "$f" ] || continue
  name=$(basename "$f")
  corpus="$build/fuzz-corpus/$name"
  mkdir -p "$corpus"
  seeds=()
  [ -d "$here/corpus/$name" ] && seeds=("$here/corpus/$name")
  echo "fuzz: $name for ${secs}s"
  if ! "$f" -max_total_time="$secs" -max_len=4096 -print_final_stats=1 "$corpus" "${seeds[@]}" \
      > "$build/fuzz-$name.log" 2>&1; then
    echo "fuzz: $name FAILED, see $build/fuzz-$name.log"; tail -30 "$build/fuzz-$name.log"; status=1
  else
    grep -E "stat::number_of_executed_units|Done" "$build/fuzz-$name.log" | tail -2
  fi
done
echo "fuzz: fuzz_py_tools (log reader, offline re-fit) for ${secs}s"
if ! "${PYTHON:-python3}" "$here/fuzz_py_tools.py" "$secs" > "$build/fuzz-fuzz_py_tools.log" 2>&1; then
  echo "fuzz: fuzz_py_tools FAILED, see $build/fuzz-fuzz_py_tools.log"; tail -40 "$build/fuzz-fuzz_py_tools.log"
  status=1
else
  grep -E "stat::number_of_executed_units" "$build/fuzz-fuzz_py_tools.log"
fi
exit $status
