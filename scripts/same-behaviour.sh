#!/usr/bin/env bash
# Behaviour unchanged, bit for bit: records short `isa train` runs (and what `isa eval` says
# of them) with one build, and compares them with another build's.
#
#   scripts/same-behaviour.sh record BIN DIR      # runs BIN (an `isa` binary), outputs in DIR
#   scripts/same-behaviour.sh compare BEFORE AFTER
#   scripts/same-behaviour.sh check BEFORE        # records target/release/isa, then compares
#
# The runs (seed fixed, RAYON_NUM_THREADS=1): shooting 12k steps, 3m 20k steps, 3m 20k steps
# stopped at 10k and resumed from its checkpoint, a navigation run that enters the goal
# phase (stopped in phase C and resumed), an IPPO run and two MAPPO runs (navigation, 3m
# 5k steps; BIN must know `--algo mappo`). Compared: every file of every
# run directory byte for byte (policies, goals, scopes, configuration, eval output), except
# the wall clock: the `sps` column of the metrics, the summary's `wall_seconds` and `time`,
# and, in the checkpoints, the same two fields of the state and the CRC that covers them
# (every tensor is compared byte for byte, and the rest of the state value for value).
# Takes about 2 minutes of one core.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"

record() {
    local bin="$1" out="$2"
    rm -rf "$out"
    mkdir -p "$out"
    export RAYON_NUM_THREADS=1
    local t=(train --no-progress)
    "$bin" "${t[@]}" --task shooting --seed 0 --steps 12000 --checkpoint-every 4000 \
        --out "$out/shooting"
    "$bin" "${t[@]}" --task 3m --seed 0 --steps 20000 --checkpoint-every 5000 --out "$out/3m"
    if "$bin" "${t[@]}" --task 3m --seed 0 --steps 20000 --checkpoint-every 5000 \
        --stop-at 10000 --out "$out/3m-resumed" 2>"$out/3m-stop.log"; then
        echo "error: the 3m run did not stop at 10k" >&2
        exit 1
    fi
    "$bin" "${t[@]}" --checkpoint-every 5000 --resume "$out/3m-resumed"
    local nav=(--task navigation --seed 5 --steps 4000 --config "$here/same-behaviour/navigation-goal.toml")
    "$bin" "${t[@]}" "${nav[@]}" --checkpoint-every 700 --out "$out/navigation"
    if "$bin" "${t[@]}" "${nav[@]}" --checkpoint-every 700 --stop-at 3000 \
        --out "$out/navigation-resumed" 2>"$out/navigation-stop.log"; then
        echo "error: the navigation run did not stop at 3000" >&2
        exit 1
    fi
    "$bin" "${t[@]}" --checkpoint-every 700 --resume "$out/navigation-resumed"
    "$bin" "${t[@]}" "${nav[@]}" --algo ippo --checkpoint-every 1000 --out "$out/ippo"
    "$bin" "${t[@]}" "${nav[@]}" --algo mappo --checkpoint-every 1000 --out "$out/mappo"
    "$bin" "${t[@]}" --task 3m --seed 0 --algo mappo --steps 5000 --checkpoint-every 2500 \
        --out "$out/3m-mappo"
    for run in shooting 3m navigation; do
        "$bin" eval --run "$out/$run" --policy explore --episodes 8 --json >"$out/$run/eval-explore.json"
    done
    "$bin" eval --run "$out/navigation" --policy goal --episodes 8 --json >"$out/navigation/eval-goal.json"
}

compare() {
    python3 - "$1" "$2" <<'PY'
import json, os, struct, sys

before, after = sys.argv[1], sys.argv[2]
CLOCK = {"wall_seconds", "time"}

def safetensors(path):
    data = open(path, "rb").read()
    n = struct.unpack("<Q", data[:8])[0]
    header = json.loads(data[8:8 + n])
    meta = header.pop("__metadata__", {}) or {}
    body = data[8 + n:]
    tensors = {k: (v["dtype"], v["shape"], body[v["data_offsets"][0]:v["data_offsets"][1]])
               for k, v in header.items()}
    return meta, tensors

def csv_rows(path):
    lines = open(path).read().splitlines()
    head = lines[0].split(",")
    sps = head.index("sps")
    return [[c for i, c in enumerate(l.split(",")) if i != sps] for l in lines]

def jsonl_rows(path):
    rows = [json.loads(l) for l in open(path)]
    for r in rows:
        r.pop("sps")
    return rows

problems, compared = [], 0
runs = sorted(d for d in os.listdir(before) if os.path.isdir(os.path.join(before, d)))
if not runs:
    sys.exit(f"no runs in {before}")
for run in runs:
    a_dir, b_dir = os.path.join(before, run), os.path.join(after, run)
    a_files = sorted(os.listdir(a_dir))
    b_files = sorted(os.listdir(b_dir)) if os.path.isdir(b_dir) else []
    if a_files != b_files:
        problems.append(f"{run}: files {a_files} before, {b_files} after")
        continue
    for f in a_files:
        a, b = os.path.join(a_dir, f), os.path.join(b_dir, f)
        compared += 1
        if f == "metrics.csv":
            same = csv_rows(a) == csv_rows(b)
        elif f == "metrics.jsonl":
            same = jsonl_rows(a) == jsonl_rows(b)
        elif f == "summary.json":
            sa, sb = json.load(open(a)), json.load(open(b))
            same = {k: v for k, v in sa.items() if k not in CLOCK} == \
                   {k: v for k, v in sb.items() if k not in CLOCK}
        elif f == "checkpoint.safetensors":
            (ma, ta), (mb, tb) = safetensors(a), safetensors(b)
            state_a, state_b = json.loads(ma.pop("state")), json.loads(mb.pop("state"))
            ma.pop("crc32"); mb.pop("crc32")
            for s in (state_a, state_b):
                for k in CLOCK:
                    s.pop(k)
            same = ma == mb and state_a == state_b and ta == tb
            if not same:
                diff = [k for k in set(ta) | set(tb) if ta.get(k) != tb.get(k)]
                diff += [k for k in set(state_a) | set(state_b) if state_a.get(k) != state_b.get(k)]
                problems.append(f"{run}/{f}: differs in {sorted(diff)[:10]}")
                continue
        else:
            same = open(a, "rb").read() == open(b, "rb").read()
        if not same:
            problems.append(f"{run}/{f} differs")
if problems:
    print("DIFFERENT:\n  " + "\n  ".join(problems))
    sys.exit(1)
print(f"same behaviour: {compared} files of {len(runs)} runs equal ({before} vs {after})")
PY
}

case "${1:-}" in
    record) record "$2" "$3" ;;
    compare) compare "$2" "$3" ;;
    check)
        after="${2%/}-after"
        record "$(cd "$here/.." && pwd)/target/release/isa" "$after"
        compare "$2" "$after"
        ;;
    *)
        sed -n '2,8p' "$0" >&2
        exit 2
        ;;
esac
