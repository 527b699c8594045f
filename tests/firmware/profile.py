#!/usr/bin/env python3
"""Where the instructions of a decision go, by source line: reads a QEMU log of
`-singlestep -d exec,nochain` (one `Trace` line per instruction, as count-instructions.sh
makes it), keeps the instructions between the markers `isa_decision_start` and
`isa_decision_end`, and maps each PC to its innermost source line and function with
`llvm-addr2line -i` (what LTO inlined is attributed to the line it came from).

    profile.py ELF LOG [TOP]     # the TOP (default 40) lines, instructions per decision
"""
import collections
import re
import subprocess
import sys

elf, log = sys.argv[1], sys.argv[2]
top = int(sys.argv[3]) if len(sys.argv) > 3 else 40
pcs, decisions, inside = collections.Counter(), 0, False
pat = re.compile(r"^Trace \d+: \S+ \[[0-9a-f]+/([0-9a-f]+)/[^\]]*\] (\S+)")
for line in open(log):
    m = pat.match(line)
    if not m:
        continue
    pc, fn = m.group(1), m.group(2)
    if fn == "isa_decision_start":
        inside = True
    elif fn == "isa_decision_end":
        if inside:
            decisions += 1
        inside = False
    elif inside:
        pcs[int(pc, 16)] += 1
if not decisions:
    sys.exit("no decision in the log")
addrs = sorted(pcs)
out = subprocess.run(
    ["llvm-addr2line", "-f", "-i", "-C", "-e", elf, "-a"] + [hex(a) for a in addrs],
    capture_output=True, text=True, check=True).stdout.splitlines()
# Output: "0xADDR", then (function, file:line) pairs, innermost first.
where, cur, k = {}, None, 0
while k < len(out):
    if out[k].startswith("0x"):
        cur = int(out[k], 16)
        where[cur] = (out[k + 1], out[k + 2])
        k += 3
        while k < len(out) and not out[k].startswith("0x"):
            k += 2
    else:
        k += 1
by_line, by_fn = collections.Counter(), collections.Counter()
for a, n in pcs.items():
    fn, loc = where.get(a, ("?", "?"))
    loc = re.sub(r".*/(isa-core|tests|library)/", r"\1/", loc)
    fn = re.sub(r"::h[0-9a-f]{16}$", "", fn)
    by_line[f"{loc} ({fn[-50:]})"] += n
    by_fn[fn[-70:]] += n
total = sum(pcs.values())
print(f"{decisions} decisions, {total / decisions:.0f} instructions each on average")
print("-- by function (innermost, after inlining)")
for fn, n in by_fn.most_common(top // 2):
    print(f"{n / decisions:8.0f}  {fn}")
print("-- by source line")
for loc, n in by_line.most_common(top):
    print(f"{n / decisions:8.0f}  {loc}")
