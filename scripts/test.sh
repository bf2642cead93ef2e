#!/usr/bin/env bash
# The whole check: formatting, lints, docs and every test, in release mode
# (the profile the main job uses, so the dependency tree compiles once).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo fmt --all -- --check
cargo clippy --release --locked --workspace --all-targets -- -D warnings
RUSTDOCFLAGS="-D warnings" cargo doc --release --locked --workspace --no-deps --quiet
cargo test --release --locked

# The Python package (docs/python.md): built and installed from this tree,
# then its tests against the command line just built, and against
# Pinocchio's RNEA and CRBA (PyPI `pin`, pinned like the other test-time
# wheels).
scripts/python.sh
if ! python3 -c 'import importlib.metadata as m, sys; sys.exit(0 if (m.version("pytest"), m.version("pin")) == ("8.4.2", "4.1.0") else 1)' 2>/dev/null; then
  echo "test: installing pytest 8.4.2 and pin 4.1.0 from PyPI" >&2
  python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore "pytest==8.4.2" "pin==4.1.0"
fi
cargo build --release --locked --quiet
python3 -m pytest -q python/tests
