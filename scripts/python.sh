#!/usr/bin/env bash
# Builds the Python package (python/: PyO3, one abi3 wheel for CPython 3.10
# and later) with maturin and installs it into python3's environment. The
# wheel links this machine's MuJoCo 2.2.2 (Debian's libmujoco), so it is
# built here, not published: its platform tag is plain `linux`.
# The build shares the workspace's lockfile and target directory (set
# CARGO_TARGET_DIR as for cargo), so after `cargo build --release` it
# compiles only PyO3 and the bindings. Sourced setup first: MuJoCo, robots.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
pip=(python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore)
if ! python3 -c 'import importlib.metadata as m, sys; sys.exit(0 if m.version("maturin") == "1.16.0" else 1)' 2>/dev/null; then
  echo "python: installing maturin 1.16.0 from PyPI" >&2
  "${pip[@]}" "maturin==1.16.0"
fi
python3 -c 'import numpy' 2>/dev/null || "${pip[@]}" "numpy>=1.22"
wheels=$(mktemp -d)
trap 'rm -rf "$wheels"' EXIT
(cd python && python3 -m maturin build --release --locked --quiet --out "$wheels")
"${pip[@]}" --force-reinstall --no-deps "$wheels"/armbond-*.whl
ls -l "$wheels"/armbond-*.whl | awk '{printf "python: installed %s (%.1f MB)\n", $NF, $5 / 1e6}' >&2
