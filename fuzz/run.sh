#!/usr/bin/env bash
# Fuzzes every target for SECONDS each (default 60) on the stable toolchain, from fresh seed
# corpora, and prints one line per target: executions, corpus size, and whether it crashed.
# Long runs stay out of CI; this is the command behind the numbers in the notes.
#   fuzz/run.sh [SECONDS] [TARGET...]
set -euo pipefail
cd "$(dirname "$0")/.."
secs="${1:-60}"; shift || true
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked
export RUSTC_BOOTSTRAP=1
cargo run --quiet --manifest-path fuzz/Cargo.toml --bin seeds
targets=("$@")
[ ${#targets[@]} -gt 0 ] || mapfile -t targets < <(cargo fuzz list --fuzz-dir fuzz | grep -vx seeds)
cargo fuzz build --fuzz-dir fuzz >/dev/null 2>&1 || cargo fuzz build --fuzz-dir fuzz
mkdir -p fuzz/logs
printf '%-22s %12s %10s %8s %s\n' target executions exec/s corpus result
for t in "${targets[@]}"; do
    log="fuzz/logs/$t.log"
    if cargo fuzz run --fuzz-dir fuzz "$t" -- -max_total_time="$secs" -print_final_stats=1 >"$log" 2>&1; then
        result=ok
    else
        result="CRASH (see $log, fuzz/artifacts/$t/)"
    fi
    execs=$(grep -oP 'stat::number_of_executed_units:\s*\K\d+' "$log" | tail -1 || echo '?')
    rate=$(grep -oP 'stat::average_exec_per_sec:\s*\K\d+' "$log" | tail -1 || echo '?')
    corpus=$(find "fuzz/corpus/$t" -type f | wc -l)
    printf '%-22s %12s %10s %8s %s\n' "$t" "$execs" "$rate" "$corpus" "$result"
done
