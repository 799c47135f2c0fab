#!/usr/bin/env bash
# Runs the portable sparse kernels' tests under Miri (undefined behaviour, out-of-bounds
# accesses and data races between the rayon tasks that write disjoint ranges of y).
#
# Needs a nightly toolchain with the miri and rust-src components:
#   rustup component add --toolchain nightly miri rust-src
# Under Miri `is_x86_feature_detected!` reports only the target's baseline features, so the
# portable kernel runs; the AVX-512 and AVX2 kernels are compared against it by the ordinary
# test run (`every_available_kernel_matches_the_portable_one`).
#
# Flags: permissive provenance because crossbeam-epoch (under rayon) casts integers to
# pointers; Tree Borrows because crossbeam-epoch is not compatible with Stacked Borrows
# (a known report in its `Local` list, rayon-rs/rayon#1185; crossbeam tests itself under
# Tree Borrows since crossbeam-rs/crossbeam#996), which is not in our code; ignore-leaks
# because rayon's global pool threads are still running when the test binary exits.
set -euo pipefail
cd "$(dirname "$0")/.."
export MIRIFLAGS="${MIRIFLAGS:--Zmiri-permissive-provenance -Zmiri-tree-borrows -Zmiri-ignore-leaks}"
cargo +nightly miri test -p prune --lib -- sparse::tests "$@"
