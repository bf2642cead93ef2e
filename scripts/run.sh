#!/usr/bin/env bash
# The main job on the built-in arm. Installs what is missing, builds once in
# release mode (the same profile the tests use) and runs armbond.
# With no arguments: `armbond verify` on the full case matrix. Arguments
# replace it, e.g. `scripts/run.sh simulate --engine bondgraph`.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
# No arguments, or only options: `armbond verify [options]`.
if [ $# -eq 0 ] || [ "${1#-}" != "$1" ]; then set -- verify "$@"; fi
exec cargo run --release --locked --quiet -- "$@"
