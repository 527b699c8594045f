#!/usr/bin/env bash
# Cargo runner: boots an image on QEMU's microbit (nRF51822, Cortex-M0) with semihosting, so the
# image's exit code becomes this script's, and the runner's arguments become the image's
# argv (what `cargo test -- NAME --exact` and `cargo nextest run` pass). A hung image is
# stopped after QEMU_TIMEOUT seconds (default 60; exit code 124).
set -uo pipefail
elf="$1"
shift
sh="enable=on,target=native,arg=$(basename "$elf")"
for a in "$@"; do
    sh+=",arg=${a//,/,,}"
done
exec timeout "${QEMU_TIMEOUT:-60}" qemu-system-arm -machine microbit \
    -nographic -semihosting-config "$sh" -kernel "$elf"
