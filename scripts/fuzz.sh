#!/usr/bin/env bash
# make fuzz: each fuzz target (fuzz/fuzz_targets) for SECONDS under cargo fuzz (libFuzzer, on
# the nightly toolchain, with AddressSanitizer), from the seeds in fuzz/seeds and the corpus
# earlier runs grew in build/fuzz/corpus. Whatever crashes, hangs (10 s) or exceeds 2 GB is
# copied to fuzz/regressions/<target>/, which tests/fuzz_regressions.rs replays in make test.
# Prints the executions per target and in all; fails if anything was found.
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

total=0
found=0
report=()
for target in "$@"; do
    corpus=build/fuzz/corpus/$target
    artifacts=build/fuzz/artifacts/$target
    mkdir -p "$corpus" "$artifacts"
    cp -n fuzz/seeds/"$target"/* "$corpus"/ 2>/dev/null || true
    log=build/fuzz/$target.log
    status=0
    cargo +nightly fuzz run "$target" "$corpus" -- \
        -max_total_time="$seconds" -print_final_stats=1 -timeout=10 -rss_limit_mb=2048 \
        -malloc_limit_mb=2048 -artifact_prefix="$artifacts/" >"$log" 2>&1 || status=$?
    execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
    execs=${execs:-0}
    total=$((total + execs))
    if [ "$status" -ne 0 ]; then
        found=1
        mkdir -p fuzz/regressions/"$target"
        cp "$artifacts"/* fuzz/regressions/"$target"/ 2>/dev/null || true
        report+=("$(printf '%-12s %12s executions in %s s  FOUND SOMETHING (exit %s): see %s, copied to fuzz/regressions/%s' "$target" "$execs" "$seconds" "$status" "$log" "$target")")
    else
        report+=("$(printf '%-12s %12s executions in %s s, no crash' "$target" "$execs" "$seconds")")
    fi
done
printf '%s\n' "${report[@]}"
printf '%-12s %12s executions\n' "in all" "$total"
exit "$found"
