#!/usr/bin/env bash
# Counts the instructions of each decision of the agent image, exactly: QEMU runs it one
# instruction per translation block (-singlestep) and logs every block it executes
# (-d exec,nochain); the instructions after the start marker's last one and before the end
# marker's first are one decision (the call into the end marker included).
# Prints flash and RAM of the image, and the per-decision count (min / median / max).
set -euo pipefail
cd "$(dirname "$0")"
cargo build --release -q --bin agent
ELF=target/thumbv7em-none-eabihf/release/agent
LOG=$(mktemp)
trap 'rm -f "$LOG"' EXIT
timeout 120 qemu-system-arm -machine mps2-an386 -cpu cortex-m4 -nographic \
    -semihosting-config enable=on,target=native -singlestep -d exec,nochain -D "$LOG" \
    -kernel "$ELF" >/dev/null
read -r text data bss _ < <(size "$ELF" | tail -1)
python3 - "$LOG" "$text" "$data" "$bss" <<'PY'
import re, sys
log, text, data, bss = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
counts, n, inside = [], 0, False
for line in open(log):
    if not line.startswith("Trace"):
        continue
    if re.search(r"\] isa_decision_start\s*$", line):
        inside, n = True, 0
    elif re.search(r"\] isa_decision_end\s*$", line) and inside:
        counts.append(n)
        inside = False
    elif inside:
        n += 1
if not counts:
    sys.exit("no decision found in the QEMU log")
counts.sort()
print(f"agent image: flash {text + data} bytes (text {text}, data {data}), static RAM {data + bss} bytes")
print(f"{len(counts)} decisions: instructions per decision min {counts[0]}, "
      f"median {counts[len(counts) // 2]}, max {counts[-1]}")
if text + data > 64 * 1024:
    sys.exit(f"the agent image ({text + data} bytes) exceeds 64 KiB of flash")
PY
