#!/usr/bin/env bash
# Cargo runner of the Cortex-M0 images: qemu-run.sh on QEMU's microbit (nRF51822).
QEMU_MACHINE=microbit exec "$(dirname "$0")/qemu-run.sh" "$@"
