#!/usr/bin/env bash
# The project's test command (README, "Set-up"): formatting, lints, every
# test of the workspace (unit, property, doc, end-to-end), and a smoke run
# of the benchmark command. Run it from anywhere; it works in the repo root.
set -euo pipefail
cd "$(dirname "$0")/.."

export DRONEPORT_SHARED="${DRONEPORT_SHARED:-$(cd .. && pwd)/shared}"
if [ ! -d "$DRONEPORT_SHARED/scenarios" ]; then
    echo "error: shared data not found at $DRONEPORT_SHARED (set DRONEPORT_SHARED)" >&2
    exit 2
fi

# The independent plan checker needs Python 3.11+ (tomllib), standard library only.
PYTHON="${PYTHON:-python3}"
if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
    echo "error: $PYTHON is not Python 3.11 or newer (set PYTHON)" >&2
    exit 2
fi
export PYTHON

# Third-party peers for the live tests (PyPI), in a venv inside the clone.
if ! cmp -s tests/requirements.txt .venv/.requirements 2>/dev/null; then
    echo "== installing the test venv (.venv, tests/requirements.txt)"
    "$PYTHON" -m venv .venv
    .venv/bin/pip install --quiet --disable-pip-version-check -r tests/requirements.txt
    cp tests/requirements.txt .venv/.requirements
fi
export DRONEPORT_PYTHON="$PWD/.venv/bin/python"

echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy"
cargo clippy --workspace --all-targets --locked -- -D warnings
echo "== cargo test"
cargo test --workspace --release --locked
echo "== planner bench --quick (smoke)"
cargo run --release --locked -q -p planner -- bench --quick > target/bench-quick.md
cat target/bench-quick.md
cargo run --release --locked -q -p planner -- bench-ipc --quick
# Coverage-guided fuzzing, briefly (FUZZING.md): every target for
# FUZZ_SECONDS (default 10) from the seeds; FUZZ_SECONDS=0 skips it.
if [ "${FUZZ_SECONDS:-10}" != 0 ]; then
    echo "== fuzz (${FUZZ_SECONDS:-10} s per target)"
    bash scripts/fuzz.sh "${FUZZ_SECONDS:-10}"
fi
