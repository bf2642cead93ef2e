#!/usr/bin/env bash
# Builds the fuzz targets with AFL++ instrumentation (cargo-afl) and fuzzes
# each for SECONDS, from its seed corpus; then prints AFL's figures and
# fails if any crash or hang was saved.
#
#   fuzz/run.sh SECONDS [TARGET...]      (default: all six targets)
#
# Findings go to $ARMBOND_FUZZ_OUT (default /var/tmp/armbond-fuzz-out)/TARGET.
# A saved crash is minimised by hand, fixed, and its input kept under
# fuzz/crashes/TARGET/, which `fuzz/replay.sh` replays in CI.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
secs="${1:?usage: fuzz/run.sh SECONDS [TARGET...]}"
shift
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(model_file params urdf mjcf drives trajectory)
out="${ARMBOND_FUZZ_OUT:-/var/tmp/armbond-fuzz-out}"
export CARGO_TARGET_DIR="${ARMBOND_FUZZ_TARGET:-/var/tmp/armbond-fuzz-target}/afl"

if ! cargo afl --version 2>/dev/null | grep -q '0\.18\.2'; then
    cargo install cargo-afl --version 0.18.2 --locked
fi
# `config --build` refuses when the runtime is already built for this rustc.
if ! ls "$HOME"/.local/share/afl.rs/rustc-*/afl.rs-0.18.2/afl/bin/afl-fuzz >/dev/null 2>&1; then
    cargo afl config --build
fi
(cd "$here" && cargo afl build --release --locked --bins)

export AFL_SKIP_CPUFREQ=1 AFL_I_DONT_CARE_ABOUT_MISSING_CRASHES=1 AFL_NO_UI=1 \
    AFL_SKIP_CRASHES=0 AFL_NO_AFFINITY=1
status=0
for t in "${targets[@]}"; do
    rm -rf "$out/$t"
    mkdir -p "$out/$t"
    # 2 s per exec: MuJoCo's model compiler takes milliseconds, a hang far more.
    cargo afl fuzz -V "$secs" -t 2000 -m none -i "$here/corpus/$t" -o "$out/$t" \
        "$CARGO_TARGET_DIR/release/$t" >"$out/$t/afl.log" 2>&1 || {
        echo "afl-fuzz failed on $t; its log:" >&2
        tail -30 "$out/$t/afl.log" >&2
        status=1
        continue
    }
    stats="$out/$t/default/fuzzer_stats"
    get() { awk -F' *: *' -v k="$1" '$1==k {print $2}' "$stats"; }
    echo "$t: $(get execs_done) execs in $(get run_time) s ($(get execs_per_sec)/s), corpus $(get corpus_count), edges $(get edges_found)/$(get total_edges) ($(get bitmap_cvg)), crashes $(get saved_crashes), hangs $(get saved_hangs)"
    if [ "$(get saved_crashes)" != 0 ] || [ "$(get saved_hangs)" != 0 ]; then
        echo "$t: findings in $out/$t/default/crashes and hangs" >&2
        status=1
    fi
done
exit $status
