#!/usr/bin/env bash
# The main job on the built-in arm. Installs what is missing, builds once in
# release mode (the same profile the tests use) and runs armbond.
# Extra arguments replace the default subcommand, e.g. `scripts/run.sh urdf`.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
if [ $# -eq 0 ]; then set -- simulate; fi
exec cargo run --release --locked --quiet -- "$@"
