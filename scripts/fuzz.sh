#!/usr/bin/env bash
# Coverage-guided fuzzing of the loaders, the IPC decoders and the bridge
# core (FUZZING.md). Usage: scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]
# (default 10 s, every target). Installs cargo-fuzz into target/tools if
# absent; seeds come from $DRONEPORT_SHARED at run time (fuzz/seeds.py).
# Runs FUZZ_JOBS targets at a time (default: one per core). Exits non-zero
# when a target finds a crash, a hang (a run over 10 s) or an allocation
# over 512 MB; the input is in fuzz/artifacts/<target>/.
set -euo pipefail
cd "$(dirname "$0")/.."

SECONDS_PER_TARGET="${1:-10}"
shift || true
TARGETS=("$@")
if [ ${#TARGETS[@]} -eq 0 ]; then
    TARGETS=(scenario wpl qgc_plan deployment ipc_msg ipc_state bridge_core bridge_state)
fi
export DRONEPORT_SHARED="${DRONEPORT_SHARED:-$(cd .. && pwd)/shared}"
# cargo-fuzz needs nightly flags (-Zsanitizer, sancov); the stable
# toolchain accepts them this way.
export RUSTC_BOOTSTRAP=1

TOOLS="$PWD/target/tools"
if [ ! -x "$TOOLS/bin/cargo-fuzz" ]; then
    echo "== installing cargo-fuzz into $TOOLS"
    CARGO_INSTALL_ROOT="$TOOLS" cargo install cargo-fuzz --locked --version 0.13.2 --quiet
fi
export PATH="$TOOLS/bin:$PATH"

python3 fuzz/seeds.py
cd fuzz
# No sanitizer: the fuzzed code has no unsafe (libFuzzer still catches
# panics, hangs, leaks of RSS and large allocations); debug assertions on,
# so arithmetic overflow is a finding too.
FLAGS=(--sanitizer none --debug-assertions)
LOGS="$PWD/../target/fuzz-logs"
mkdir -p "$LOGS"
echo "== cargo fuzz build (log: target/fuzz-logs/build.log)"
if ! cargo fuzz build "${FLAGS[@]}" >"$LOGS/build.log" 2>&1; then
    tail -n 40 "$LOGS/build.log" >&2
    exit 1
fi
# One target: its log in target/fuzz-logs/<target>.log, its exit status
# in <target>.rc.
run_target() {
    local t="$1" rc=0
    mkdir -p "corpus/$t" "artifacts/$t"
    cargo fuzz run "${FLAGS[@]}" "$t" "corpus/$t" -- \
        -max_total_time="$SECONDS_PER_TARGET" -timeout=10 -rss_limit_mb=2048 \
        -malloc_limit_mb=512 -max_len=65536 -print_final_stats=1 \
        -artifact_prefix="artifacts/$t/" >"$LOGS/$t.log" 2>&1 || rc=$?
    echo "$rc" >"$LOGS/$t.rc"
}
# FUZZ_JOBS targets at a time (default: the number of cores).
JOBS="${FUZZ_JOBS:-$(nproc)}"
failed=()
for ((i = 0; i < ${#TARGETS[@]}; i += JOBS)); do
    batch=("${TARGETS[@]:i:JOBS}")
    echo "== fuzz ${batch[*]} (${SECONDS_PER_TARGET} s each, logs in target/fuzz-logs/)"
    for t in "${batch[@]}"; do run_target "$t" & done
    wait
    for t in "${batch[@]}"; do
        echo "-- $t"
        grep -E '^#[0-9]+[[:space:]]+(INITED|DONE)|^stat::(number_of_executed_units|peak_rss_mb)' "$LOGS/$t.log" || true
        if [ "$(cat "$LOGS/$t.rc")" -ne 0 ]; then
            grep -E -A 30 'panicked|ERROR: libFuzzer|SUMMARY' "$LOGS/$t.log" | head -n 60 >&2 || tail -n 40 "$LOGS/$t.log" >&2
            failed+=("$t")
        fi
    done
done
if [ ${#failed[@]} -ne 0 ]; then
    echo "error: fuzz targets failed: ${failed[*]}; inputs in fuzz/artifacts/<target>/" >&2
    exit 1
fi
