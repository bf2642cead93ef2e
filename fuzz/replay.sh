#!/usr/bin/env bash
# Replays every seed and every saved fuzzing find through the fuzz targets,
# built plainly (no AFL needed): each must finish without a panic. Run by
# .ci/run; a find that is fixed stays here as a regression input.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
export CARGO_TARGET_DIR="${ARMBOND_FUZZ_TARGET:-/var/tmp/armbond-fuzz-target}/plain"
(cd "$here" && cargo build --release --locked --quiet --bins)
for t in model_file params urdf mjcf drives trajectory; do
    # A hang is a failure too: a whole directory replays in seconds to a
    # minute, so ten minutes means an input hangs.
    timeout 600 "$CARGO_TARGET_DIR/release/$t" "$here/corpus/$t" "$here/crashes/$t"
done
