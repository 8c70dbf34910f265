#!/usr/bin/env bash
# The whole test suite: Rust (all workspace crates) and, where the venv exists, Python (training/).
# Run ./scripts/setup.sh first on a fresh machine (the README's test command does both).
set -euo pipefail
cd "$(dirname "$0")/.."
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
chmod 700 "$XDG_RUNTIME_DIR"

cargo test --workspace

if [ -x .venv/bin/python ] && [ -d training/tests ]; then
  .venv/bin/python -m pytest -q training/tests
else
  echo "test.sh: no .venv or training/tests; Python tests not run"
fi
