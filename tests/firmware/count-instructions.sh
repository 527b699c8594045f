#!/usr/bin/env bash
# Measures the agent images: flash, RAM (statics plus the deepest stack, which each image
# reports by stack painting) and the instructions of each decision, exactly: QEMU runs the
# image one instruction per translation block (-singlestep) and logs every block it executes
# (-d exec,nochain); the instructions after the start marker's last one and before the end
# marker's first are one decision (the call into the end marker included).
#
#   ./count-instructions.sh                    # navigation-f32 (the Cortex-M4F image)
#   ./count-instructions.sh navigation-int8    # one image by name
#   ./count-instructions.sh --all              # every image, one line each
#
# Prints `IMAGE on MACHINE: flash N bytes, RAM N bytes, instructions per decision median N`
# (then min, max and the parts), and fails if an image makes a decision the host did not or
# exceeds its flash or RAM budget; a median above the image's instruction target is reported
# (`over its instruction target`), not failed: the targets are goals, not all met.
set -euo pipefail
cd "$(dirname "$0")"
command -v defmt-print >/dev/null ||
    { echo "defmt-print is needed (cargo install defmt-print --locked --version 1.2.0)" >&2; exit 2; }

# name | bin | target | machine (QEMU arguments) | flash budget | RAM budget | instruction budget
IMAGES=(
    "navigation-f32|agent|thumbv7em-none-eabihf|mps2-an386|65536|0|3000"
    "navigation-int8|agent-int8|thumbv6m-none-eabi|microbit|32768|2048|8000"
    "3m-f32|agent-3m-f32|thumbv7em-none-eabihf|mps2-an386|4194304|0|60000"
    "3m-int8|agent-3m-int8|thumbv7em-none-eabihf|mps2-an386|4194304|0|25000"
)

measure() {
    local name="$1" bin="$2" target="$3" machine="$4" flash_max="$5" ram_max="$6" insn_max="$7"
    local qemu=(-machine "$machine")
    [ "$machine" = mps2-an386 ] && qemu+=(-cpu cortex-m4)
    cargo build --release -q --target "$target" --bin "$bin"
    local elf="target/$target/release/$bin" log out
    log=$(mktemp)
    # The images log through defmt: their output is decoded by defmt-print (see qemu-run.sh).
    out=$(timeout 300 qemu-system-arm "${qemu[@]}" -nographic \
        -semihosting-config enable=on,target=native -singlestep -d exec,nochain -D "$log" \
        -kernel "$elf" | defmt-print -e "$elf" stdin) ||
        { echo "$out" >&2; rm -f "$log"; echo "$name: the image failed" >&2; return 1; }
    read -r text data bss _ < <(size "$elf" | tail -1)
    python3 - "$log" "$name" "$machine" "$text" "$data" "$bss" "$flash_max" "$ram_max" "$insn_max" "$out" <<'PY'
import re, sys
log, name, machine = sys.argv[1:4]
text, data, bss, flash_max, ram_max, insn_max = map(int, sys.argv[4:10])
out = sys.argv[10]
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
    sys.exit(f"{name}: no decision found in the QEMU log")
m = re.search(r"stack used (\d+) bytes", out)
if not m:
    sys.exit(f"{name}: the image did not report its stack")
stack = int(m.group(1))
counts.sort()
flash, ram = text + data, data + bss + stack
print(f"{name} on {machine}: flash {flash} bytes, RAM {ram} bytes, instructions per decision "
      f"median {counts[len(counts) // 2]} (min {counts[0]}, max {counts[-1]}, {len(counts)} "
      f"decisions; RAM = statics {data + bss} + stack {stack})")
bad = []
if flash > flash_max:
    bad.append(f"flash {flash} > {flash_max}")
if ram_max and ram > ram_max:
    bad.append(f"RAM {ram} > {ram_max}")
if counts[len(counts) // 2] > insn_max:
    print(f"{name}: over its instruction target: median {counts[len(counts) // 2]} > {insn_max}")
if bad:
    print(f"{name}: over budget: " + ", ".join(bad), file=sys.stderr)
    sys.exit(2)
PY
    local rc=$?
    rm -f "$log"
    return $rc
}

want="${1:-navigation-f32}"
rc=0
for spec in "${IMAGES[@]}"; do
    IFS='|' read -r name bin target machine flash ram insn <<<"$spec"
    if [ "$want" = --all ] || [ "$want" = "$name" ]; then
        measure "$name" "$bin" "$target" "$machine" "$flash" "$ram" "$insn" || rc=1
        found=1
    fi
done
[ -n "${found:-}" ] || { echo "unknown image $want" >&2; exit 2; }
exit $rc
