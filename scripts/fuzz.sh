#!/usr/bin/env bash
# make fuzz: each fuzz target (fuzz/fuzz_targets) for SECONDS under cargo fuzz (libFuzzer, on
# the nightly toolchain, with AddressSanitizer), from the seeds in fuzz/seeds and the corpus
# earlier runs grew in build/fuzz/corpus. Whatever crashes, hangs (10 s) or exceeds 2 GB is
# copied to fuzz/regressions/<target>/, which tests/fuzz_regressions.rs replays in make test.
# The targets run as many at a time as there are cores. Prints the executions per target and
# in all; fails if anything was found.
set -euo pipefail
seconds=$1
shift
cd "$(dirname "$0")/.."

if ! rustup toolchain list | grep -q '^nightly'; then
    echo "make fuzz: installing the nightly toolchain (cargo fuzz needs it)"
    rustup toolchain install nightly --profile minimal
fi
if ! cargo fuzz --version >/dev/null 2>&1; then
    echo "make fuzz: installing cargo-fuzz"
    cargo install cargo-fuzz --locked
fi

# One target's run; its line of the report in build/fuzz/<target>.result.
fuzz_one() {
    local target=$1 corpus=build/fuzz/corpus/$1 artifacts=build/fuzz/artifacts/$1
    local log=build/fuzz/$1.log status=0 execs
    mkdir -p "$corpus" "$artifacts"
    cp -n fuzz/seeds/"$target"/* "$corpus"/ 2>/dev/null || true
    cargo +nightly fuzz run "$target" "$corpus" -- \
        -max_total_time="$seconds" -print_final_stats=1 -timeout=10 -rss_limit_mb=2048 \
        -malloc_limit_mb=2048 -artifact_prefix="$artifacts/" >"$log" 2>&1 || status=$?
    execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
    execs=${execs:-0}
    if [ "$status" -ne 0 ]; then
        mkdir -p fuzz/regressions/"$target"
        cp "$artifacts"/* fuzz/regressions/"$target"/ 2>/dev/null || true
        printf '%s %s FOUND SOMETHING (exit %s): see %s, copied to fuzz/regressions/%s\n' \
            "$target" "$execs" "$status" "$log" "$target" >build/fuzz/"$target".result
    else
        printf '%s %s no crash\n' "$target" "$execs" >build/fuzz/"$target".result
    fi
}

# Built once, then the targets run as many at a time as there are cores.
mkdir -p build/fuzz
cargo +nightly fuzz build >build/fuzz/build.log 2>&1 || { cat build/fuzz/build.log; exit 2; }
jobs_max=$(nproc)
for target in "$@"; do
    while [ "$(jobs -rp | wc -l)" -ge "$jobs_max" ]; do
        wait -n || true
    done
    rm -f build/fuzz/"$target".result
    fuzz_one "$target" &
done
wait

total=0
found=0
for target in "$@"; do
    read -r name execs verdict <build/fuzz/"$target".result
    total=$((total + execs))
    case "$verdict" in no*) ;; *) found=1 ;; esac
    printf '%-12s %12s executions in %s s, %s\n' "$name" "$execs" "$seconds" "$verdict"
done
printf '%-12s %12s executions (%s targets, %s at a time)\n' "in all" "$total" "$#" "$jobs_max"
exit "$found"
