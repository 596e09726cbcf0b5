#!/usr/bin/env bash
# Fuzz smoke test (issue 8): build the cargo-fuzz targets in fuzz/ and run each one for a
# bounded time, starting from the committed seeds (fuzz/seeds/<target>) plus whatever
# fuzz/corpus/<target> already holds. Exits non-zero when a target crashes: a panic (a
# broken invariant), a sanitizer report, a timeout (a hang) or running out of memory; the
# crashing input is left in fuzz/artifacts/<target>/ and its path printed.
#
# Toolchain: nightly with AddressSanitizer when a nightly toolchain is installed; else the
# stable toolchain with RUSTC_BOOTSTRAP=1 and `--sanitizer none` (coverage-guided, panics
# and hangs still caught; no ASan, which safe Rust rarely needs). cargo-fuzz is installed
# with `cargo install` when missing.
#
# Environment:
#   FUZZ_SECONDS    run time per target [s] (default 30)
#   FUZZ_TARGETS    space-separated targets (default: all, from `cargo fuzz list`)
#   FUZZ_TOOLCHAIN  auto (default), nightly or stable
#   FUZZ_SANITIZER  with nightly: address (default) or none. `.ci/run` sets none: slung
#                   has no unsafe code (#![forbid(unsafe_code)]), so ASan watches only the
#                   dependencies, and it costs about 75 s of the 5 min build (288 s with,
#                   214 s without, on 2 cores); panics, hangs and OOM are caught either way
#   FUZZ_TIMEOUT    per-input time limit [s] before libFuzzer reports a hang (default 10)
#   FUZZ_REPLAY_TIMEOUT  the same for the replay target (default 5)
#   FUZZ_TARGET_DIR build directory (default fuzz/target, fuzz/target-stable for stable)
#   FUZZ_CORPUS     corpus root, one folder per target (default fuzz/corpus)
#   FUZZ_JOBS       how many targets run at a time (1 to 64, default 1; `.ci/run` sets 2, one per
#                   core)
#   FUZZ_PHASE      all (default): build, then run; build: only build the targets; run:
#                   only run them (building what is missing first). `.ci/run` builds in
#                   the background while the tests run, then runs
set -euo pipefail

cd "$(dirname "$0")/.."

seconds="${FUZZ_SECONDS:-30}"
timeout_s="${FUZZ_TIMEOUT:-10}"
toolchain="${FUZZ_TOOLCHAIN:-auto}"
corpus="${FUZZ_CORPUS:-fuzz/corpus}"
phase="${FUZZ_PHASE:-all}"
jobs="${FUZZ_JOBS:-1}"
# Digits only, read in base 10 (00 is 0, refused; 08 is 8, not an octal error), and at most
# 64: each job is a libFuzzer process of its own.
case "$jobs" in
'' | *[!0-9]*) jobs=bad ;;
*)
    jobs="${jobs#"${jobs%%[!0]*}"}" # without its leading zeros
    [ "${#jobs}" -le 2 ] && jobs=$((10#${jobs:-0})) || jobs=bad
    ;;
esac
if [ "$jobs" = bad ] || [ "$jobs" -lt 1 ] || [ "$jobs" -gt 64 ]; then
    echo "fuzz-smoke: FUZZ_JOBS must be a whole number from 1 to 64, not '${FUZZ_JOBS}'" >&2
    exit 2
fi
case "$phase" in
all | build | run) ;;
*)
    echo "fuzz-smoke: FUZZ_PHASE must be all, build or run, not '$phase'" >&2
    exit 2
    ;;
esac

if ! cargo fuzz --version >/dev/null 2>&1; then
    echo "fuzz-smoke: cargo-fuzz missing, installing it"
    cargo install cargo-fuzz --locked || cargo install cargo-fuzz
fi

have_nightly=false
if command -v rustup >/dev/null 2>&1 && rustup toolchain list 2>/dev/null | grep -q '^nightly'; then
    have_nightly=true
fi
case "$toolchain" in
auto) if $have_nightly; then toolchain=nightly; else toolchain=stable; fi ;;
nightly | stable) ;;
*)
    echo "fuzz-smoke: FUZZ_TOOLCHAIN must be auto, nightly or stable, not '$toolchain'" >&2
    exit 2
    ;;
esac
if [ "$toolchain" = nightly ]; then
    cargo=(cargo +nightly fuzz)
    case "${FUZZ_SANITIZER:-address}" in
    address) flags=() ;;
    none) flags=(--sanitizer none) ;;
    *)
        echo "fuzz-smoke: FUZZ_SANITIZER must be address or none, not '$FUZZ_SANITIZER'" >&2
        exit 2
        ;;
    esac
    # A separate target directory per toolchain and sanitizer, so switching does not
    # rebuild the other.
    target_dir=fuzz/target
    [ ${#flags[@]} -gt 0 ] && target_dir=fuzz/target-nosan
else
    export RUSTC_BOOTSTRAP=1
    cargo=(cargo fuzz)
    flags=(--sanitizer none)
    target_dir=fuzz/target-stable
fi
target_dir="${FUZZ_TARGET_DIR:-$target_dir}"
flags+=(--target-dir "$target_dir")
echo "fuzz-smoke: toolchain $toolchain (${cargo[*]} ${flags[*]}), ${seconds} s per target, phase $phase"

start=$(date +%s)
mkdir -p fuzz/artifacts
build_log=fuzz/artifacts/smoke-build.log
if ! "${cargo[@]}" build "${flags[@]}" 2>&1 | tee "$build_log"; then
    # Only a toolchain that refuses the unstable flags is a reason to skip; a target that
    # does not compile is a failure like any other.
    if [ "$toolchain" = stable ] &&
        grep -qiE 'only (be used|accepted) on the nightly|unstable|RUSTC_BOOTSTRAP' "$build_log"; then
        echo "fuzz-smoke: SKIPPED: this stable toolchain refuses cargo-fuzz's unstable flags even" \
            "with RUSTC_BOOTSTRAP=1; install a nightly toolchain (rustup toolchain install nightly)"
        exit 0
    fi
    echo "fuzz-smoke: FAILED to build the fuzz targets (log: $build_log)" >&2
    exit 1
fi
echo "fuzz-smoke: built in $(($(date +%s) - start)) s"
[ "$phase" = build ] && exit 0

if [ -n "${FUZZ_TARGETS:-}" ]; then
    read -r -a targets <<<"$FUZZ_TARGETS"
else
    mapfile -t targets < <("${cargo[@]}" list)
fi

# One target: its libFuzzer run, its log, and a status file that says whether it passed.
run_target() {
    local t=$1 log dirs extra t_timeout
    mkdir -p "$corpus/$t" "fuzz/artifacts/$t"
    dirs=("$corpus/$t")
    [ -d "fuzz/seeds/$t" ] && dirs+=("fuzz/seeds/$t")
    extra=()
    [ -f "fuzz/$t.dict" ] && extra+=("-dict=fuzz/$t.dict")
    t_timeout="$timeout_s"
    case "$t" in
    # The whole replay pipeline (issue 13): every stage is bounded by its input, so a few
    # seconds per input is plenty and a hang is a failure; inputs of at most 8 KiB.
    replay)
        t_timeout="${FUZZ_REPLAY_TIMEOUT:-5}"
        extra+=("-max_len=8192")
        ;;
    esac
    log="fuzz/artifacts/$t/smoke.log"
    rm -f "fuzz/artifacts/$t/smoke.ok"
    if "${cargo[@]}" run "${flags[@]}" "$t" "${dirs[@]}" -- \
        -max_total_time="$seconds" -timeout="$t_timeout" -rss_limit_mb=2048 \
        -print_final_stats=1 "${extra[@]}" >"$log" 2>&1; then
        touch "fuzz/artifacts/$t/smoke.ok"
    fi
}

# FUZZ_JOBS targets at a time (each is one libFuzzer process, one core); the results are
# printed in the targets' order once all have run.
for t in "${targets[@]}"; do
    echo "fuzz-smoke: $t for ${seconds} s"
    run_target "$t" &
    while [ "$(jobs -rp | wc -l)" -ge "$jobs" ]; do wait -n || true; done
done
wait
failed=()
for t in "${targets[@]}"; do
    log="fuzz/artifacts/$t/smoke.log"
    if [ -f "fuzz/artifacts/$t/smoke.ok" ]; then
        # The last status line: executions, coverage, features, corpus.
        grep -E '^#[0-9]+' "$log" | tail -n 1 | sed "s/^/fuzz-smoke: $t: /"
    else
        echo "fuzz-smoke: $t CRASHED; last lines of $log:" >&2
        tail -n 40 "$log" >&2
        failed+=("$t")
    fi
done

echo "fuzz-smoke: done in $(($(date +%s) - start)) s"
if [ ${#failed[@]} -gt 0 ]; then
    echo "fuzz-smoke: FAILED: ${failed[*]} (inputs in fuzz/artifacts/<target>/)" >&2
    exit 1
fi
echo "fuzz-smoke: ${#targets[@]} targets passed"
