#!/usr/bin/env bash
# Cargo runner: boots an image on QEMU's mps2-an386 (Cortex-M4F; QEMU_MACHINE=microbit: the
# nRF51822's Cortex-M0, as qemu-run-m0.sh sets it) with semihosting, so the image's exit
# code becomes this script's, and the runner's arguments become the image's argv (what
# `cargo test -- NAME --exact` and `cargo nextest run` pass). A hung image is stopped after
# QEMU_TIMEOUT seconds (default 60; exit code 124). An image that logs through defmt (it links
# a global logger, `_defmt_acquire`) has its log decoded by `defmt-print` against the image's
# own string table; the exit code is still QEMU's.
set -uo pipefail
elf="$1"
shift
sh="enable=on,target=native,arg=$(basename "$elf")"
for a in "$@"; do
    sh+=",arg=${a//,/,,}"
done
case "${QEMU_MACHINE:-mps2-an386}" in
    mps2-an386) machine=(-machine mps2-an386 -cpu cortex-m4) ;;
    microbit) machine=(-machine microbit) ;;
    *) echo "qemu-run.sh: unknown QEMU_MACHINE ${QEMU_MACHINE}" >&2; exit 2 ;;
esac
qemu=(timeout "${QEMU_TIMEOUT:-60}" qemu-system-arm "${machine[@]}"
    -nographic -semihosting-config "$sh" -kernel "$elf")
# (grep without -q: under pipefail an early exit would make nm's SIGPIPE the status.)
if nm "$elf" 2>/dev/null | grep ' T _defmt_acquire$' >/dev/null; then
    if ! command -v defmt-print >/dev/null; then
        echo "qemu-run.sh: $elf logs through defmt; install defmt-print" \
            "(cargo install defmt-print --locked --version 1.2.0)" >&2
        exit 2
    fi
    "${qemu[@]}" | defmt-print -e "$elf" stdin
    exit "${PIPESTATUS[0]}"
fi
exec "${qemu[@]}"
