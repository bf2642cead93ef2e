#!/usr/bin/env bash
# The whole check: formatting, lints, docs and every test, in release mode
# (the profile the main job uses, so the dependency tree compiles once).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo fmt --all -- --check
cargo clippy --release --locked --all-targets -- -D warnings
RUSTDOCFLAGS="-D warnings" cargo doc --release --locked --no-deps --quiet
cargo test --release --locked
