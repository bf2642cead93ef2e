#!/usr/bin/env bash
# SHA-256 of a MuJoCo include directory's headers (INCLUDE_DIR/mujoco/*.h),
# each file's name and bytes in name order: the digest scripts/gen-bindings.sh
# writes into the bindings and tests/mujoco_versions.rs recomputes.
set -euo pipefail
cd "$1/mujoco"
for h in $(ls -- *.h | LC_ALL=C sort); do
  printf '%s\n' "$h"
  cat -- "$h"
done | sha256sum | cut -d' ' -f1
