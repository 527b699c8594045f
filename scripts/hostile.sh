#!/usr/bin/env bash
# Hostile inputs against the `isa` and `firmware-sim` binaries, in the categories of issue 18,
# and a table of what came of them: bad inputs tried, clean errors, panics, hangs (over 60 s),
# crashes (a signal), garbage accepted (exit 0, or a bad configuration that got as far as the
# memory check), and long errors (a clean refusal whose message is over 2,000 bytes).
#
# A clean error: a non-zero exit, `error: ...` on stderr, no panic, under 2,000 bytes. For the
# concurrent writers and the full disk, the outcome is checked as well (one writer wins and
# its metrics are whole; the failing write is named, no `.tmp` stays, nothing is left at
# 0 bytes, good files are kept byte for byte).
#
# Usage: scripts/hostile.sh [WORK_DIR]   (release binaries: cargo build --release -p
# host-trainer --bin isa && cargo build --release -p firmware-sim; ISA=... FW=... to use
# others). About half a minute.
set -euo pipefail
cd "$(dirname "$0")/.."
ISA=${ISA:-$PWD/target/release/isa}
FW=${FW:-$PWD/target/release/firmware-sim}
work=${1:-$(mktemp -d /tmp/isa-hostile.XXXXXX)}
mkdir -p "$work"
export RAYON_NUM_THREADS=1
for b in "$ISA" "$FW"; do
    [ -x "$b" ] || { echo "error: $b is missing (cargo build --release -p host-trainer --bin isa; cargo build --release -p firmware-sim)" >&2; exit 1; }
done

declare -A tried clean panics hangs crashes garbage long
cats=()
tally() { # tally CATEGORY OUTCOME
    local c=$1 o=$2
    if [ -z "${tried[$c]+x}" ]; then
        cats+=("$c")
        tried[$c]=0 clean[$c]=0 panics[$c]=0 hangs[$c]=0 crashes[$c]=0 garbage[$c]=0 long[$c]=0
    fi
    tried[$c]=$((tried[$c] + 1))
    case $o in
        clean) clean[$c]=$((clean[$c] + 1)) ;;
        panic) panics[$c]=$((panics[$c] + 1)) ;;
        hang) hangs[$c]=$((hangs[$c] + 1)) ;;
        crash) crashes[$c]=$((crashes[$c] + 1)) ;;
        garbage) garbage[$c]=$((garbage[$c] + 1)) ;;
        long) long[$c]=$((long[$c] + 1)) ;;
    esac
    if [ "$o" != clean ]; then
        echo "  [$c] $o: $last_cmd" | cut -c1-300
        head -c 300 "$work/err" | sed 's/^/    /'
        echo
    fi
}

# The outcome of the last command (exit code $1, stderr in $work/err).
outcome() {
    local rc=$1
    if grep -q "panicked" "$work/err"; then echo panic
    elif [ "$rc" = 124 ]; then echo hang
    elif [ "$rc" -gt 128 ]; then echo crash
    elif [ "$rc" = 0 ] || grep -q "needs an estimated" "$work/err"; then echo garbage
    elif [ "$(wc -c < "$work/err")" -gt 2000 ]; then echo long
    elif grep -q "^error" "$work/err"; then echo clean
    else echo long
    fi
}

# probe CATEGORY [STDIN_FILE] -- COMMAND...: a command that must fail cleanly.
probe() {
    local c=$1 input=/dev/null
    shift
    if [ "$1" != "--" ]; then input=$1; shift; fi
    shift
    last_cmd="$*"
    set +e
    timeout 60 "$@" < "$input" > "$work/out" 2> "$work/err"
    local rc=$?
    set -e
    tally "$c" "$(outcome $rc)"
}

# A tiny run's configuration (seconds) and one finished run of it to corrupt.
tiny=$work/tiny.toml
cat > "$tiny" <<'EOF'
scope_transitions = 300
scope_episodes_per_draw = 1
num_envs = 2
buffer_episodes = 4
episodes_per_update = 2
update_epochs = 1
hidden = 4
test_interval = 300
test_episodes = 2
EOF
good=$work/good-run
rm -rf "$good"
"$ISA" train --task shooting --steps 1500 --config "$tiny" --out "$good" --no-progress > /dev/null
"$ISA" export --run "$good" --policy explore --out "$work/good.isa" > /dev/null

# ---- 1. Unbounded configuration values ------------------------------------------------------
echo "== configuration values"
keys=$(sed -n 's/^| `\([a-z_0-9]*\)`.*/\1/p; s/^| `\([a-z_0-9]*\)`, `\([a-z_0-9]*\)`.*/\2/p' \
    host-trainer/README.md | sort -u)
keys="$keys alpha_1 beta_1 team_reward_weight ent_coef gae_lambda total_steps"
n=0
for key in $(echo "$keys" | tr ' ' '\n' | sort -u); do
    for v in -1 -1e30 1e30 nan inf -inf 18446744073709551616 '"x"' '[1]' '{ a = 1 }' 1e400; do
        n=$((n + 1))
        printf '%s = %s\n' "$key" "$v" > "$work/c$n.toml"
        probe config -- "$ISA" train --task navigation --config "$work/c$n.toml" \
            --max-memory 1 --out "$work/cfg-run" --no-progress
    done
done
for text in 'algo = "bogus"' 'ablation = 3' 'goal_init = "later"' 'special_bonus = -1' \
    'hiden = 3' '[config]' 'hidden = 12\nhidden = 13' 'x = ' '= 1'; do
    n=$((n + 1))
    printf "$text\n" > "$work/c$n.toml"
    probe config -- "$ISA" train --task navigation --config "$work/c$n.toml" \
        --max-memory 1 --out "$work/cfg-run" --no-progress
done
python3 - "$work" <<'EOF'
import sys
w = sys.argv[1]
open(f"{w}/big-str.toml", "w").write('hidden = "' + "x" * 10_000_000 + '"\n')
open(f"{w}/big-num.toml", "w").write("hidden = " + "9" * 10_000_000 + "\n")
open(f"{w}/big-key.toml", "w").write("x" * 10_000_000 + " = 1\n")
EOF
for f in big-str big-num big-key; do
    probe config -- "$ISA" train --task navigation --config "$work/$f.toml" --max-memory 1 \
        --out "$work/cfg-run" --no-progress
done
for a in "--steps 9223372036854775808" "--steps 0" "--episodes-per-draw 1000000000" \
    "--max-memory 0" "--max-memory -5" "--max-memory 1e400" "--threads 0" "--agents 0"; do
    # shellcheck disable=SC2086
    probe config -- "$ISA" train --task navigation $a --out "$work/cfg-run" --no-progress
done

# ---- 2. Concurrent run folders --------------------------------------------------------------
echo "== concurrent writers"
metrics_whole() { # every CSV row has 11 fields, no env_step twice, JSON lines parse
    python3 - "$1" <<'EOF'
import json, sys
d = sys.argv[1]
rows = open(f"{d}/metrics.csv").read().splitlines()
assert rows[0].startswith("env_step,phase,"), rows[0]
steps = [r.split(",")[0] for r in rows[1:]]
assert all(len(r.split(",")) == 11 for r in rows[1:]), rows
assert len(steps) == len(set(steps)), steps
js = [json.loads(l) for l in open(f"{d}/metrics.jsonl")]
assert [str(j["env_step"]) for j in js] == steps
EOF
}
for trial in 1 2 3; do
    for mode in fresh resume; do
        d=$work/conc-$mode-$trial
        rm -rf "$d"
        if [ $mode = fresh ]; then
            args=(train --task shooting --steps 3000 --config "$tiny" --out "$d" --no-progress)
        else
            cp -r "$good" "$d"
            rm -f "$d/running.json"
            args=(train --resume "$d" --no-progress)
        fi
        last_cmd="two isa ${args[*]} at once"
        set +e
        timeout 120 "$ISA" "${args[@]}" > /dev/null 2> "$work/err1" &
        p1=$!
        timeout 120 "$ISA" "${args[@]}" > /dev/null 2> "$work/err2" &
        p2=$!
        wait $p1; r1=$?
        wait $p2; r2=$?
        set -e
        cat "$work/err1" "$work/err2" > "$work/err"
        if grep -q panicked "$work/err"; then o=panic
        elif [ $r1 = 124 ] || [ $r2 = 124 ]; then o=hang
        elif [ $r1 -gt 128 ] || [ $r2 -gt 128 ]; then o=crash
        elif [ $((r1 == 0)) -eq $((r2 == 0)) ]; then o=garbage # both won or both lost
        elif grep -q "is in use: .* pid [0-9]* writes it" "$work/err" && metrics_whole "$d"; then o=clean
        else o=garbage
        fi
        tally concurrent "$o"
    done
done

# ---- 3. A full disk (a file-size limit, SIGXFSZ ignored: writes fail with EFBIG) -------------
echo "== full disk"
# Each case at limits below the size of the file it must write: the checkpoint (about 80 KB),
# scope.json (about 10 KB), the .isa (under 1 KB: no room at all), a 3m GIF (about 100 KB).
"$ISA" render --task 3m --out "$work/good.gif" > /dev/null
for case in fresh resume scope export render; do
    case $case in
        fresh | resume) limits="0 4 16 40" ;;
        scope) limits="0 2 4 8" ;;
        export) limits="0" ;;
        render) limits="0 4 16" ;;
    esac
    for kib in $limits; do
        d=$work/disk-$case-$kib
        rm -rf "$d"
        cp -r "$good" "$d"
        rm -f "$d/running.json"
        cp "$work/good.isa" "$d/good.isa"
        cp "$work/good.gif" "$d/good.gif"
        case $case in
            fresh) rm -rf "$d"; cmd=(train --task shooting --steps 1500 --config "$tiny" --out "$d" --no-progress) ;;
            resume) cmd=(train --resume "$d" --no-progress) ;;
            scope) cmd=(scope --task shooting --json "$d/scope.json") ;;
            export) cmd=(export --run "$d" --policy explore --out "$d/good.isa") ;;
            render) cmd=(render --task 3m --out "$d/good.gif") ;;
        esac
        sums() { [ -d "$d" ] && (cd "$d" && md5sum checkpoint.safetensors scope.json good.isa good.gif explore.safetensors 2>/dev/null) || true; }
        before=$(sums)
        last_cmd="ulimit -f $kib; isa ${cmd[*]}"
        # stderr through a pipe: a file would be limited too.
        set +e
        timeout 120 bash -c "trap '' XFSZ; ulimit -f $kib; exec \"\$0\" \"\$@\" 2>&1 >/dev/null" \
            "$ISA" "${cmd[@]}" | cat > "$work/err"
        rc=${PIPESTATUS[0]}
        set -e
        o=$(outcome "$rc")
        if [ "$o" = clean ]; then
            if ! grep -q "File too large" "$work/err"; then o=garbage
            elif [ -d "$d" ] && [ -n "$(find "$d" -name '*.tmp*' -o -type f -size 0)" ]; then o=garbage
            elif [ "$case" != fresh ] && [ "$before" != "$(sums)" ]; then o=garbage
            fi
        fi
        tally full-disk "$o"
    done
done

# ---- 4. Weights -----------------------------------------------------------------------------
echo "== weights"
python3 - "$work" "$good/explore.safetensors" "$work/good.isa" <<'EOF'
import json, random, struct, sys, zlib
w, st_path, isa_path = sys.argv[1], sys.argv[2], sys.argv[3]
raw = open(st_path, "rb").read()
n = struct.unpack("<Q", raw[:8])[0]
header = json.loads(raw[8:8 + n])
data = bytearray(raw[8 + n:])
rng = random.Random(18)
names = sorted(k for k in header if k != "__metadata__")

def write(path, header, data):
    h = json.dumps(header, separators=(",", ":")).encode()
    h += b" " * (-len(h) % 8)
    open(path, "wb").write(struct.pack("<Q", len(h)) + h + bytes(data))

def seal(header, data):
    crc = 0
    for k in names:
        a, b = header[k]["data_offsets"]
        crc = zlib.crc32(k.encode(), crc)
        crc = zlib.crc32(bytes(data[a:b]), crc)
    header = dict(header)
    header["__metadata__"] = {"crc32": "%08x" % crc}
    return header

k = 0
def case(header, data):
    global k
    k += 1
    write(f"{w}/st-{k}.safetensors", header, data)

for v in [float("nan")] * 5 + [float("inf"), float("-inf")]:
    d = bytearray(data)
    name = rng.choice(names)
    a, b = header[name]["data_offsets"]
    at = a + 4 * rng.randrange((b - a) // 4)
    d[at:at + 4] = struct.pack("<f", v)
    case(seal(header, d), d)                       # a NaN under a right checksum
for _ in range(2):                                 # a NaN in a file without one
    d = bytearray(data)
    d[4:8] = struct.pack("<f", float("nan"))
    h = {k2: v2 for k2, v2 in header.items() if k2 != "__metadata__"}
    case(h, d)
for _ in range(10):                                # a flipped bit
    d = bytearray(data)
    d[rng.randrange(len(d))] ^= 1 << rng.randrange(8)
    case(header, d)
for _ in range(5):                                 # cut short
    k += 1
    open(f"{w}/st-{k}.safetensors", "wb").write(raw[:rng.randrange(len(raw))])
for _ in range(5):                                 # a damaged header
    r = bytearray(raw)
    for _ in range(4):
        r[rng.randrange(8, 8 + n)] = rng.randrange(256)
    k += 1
    open(f"{w}/st-{k}.safetensors", "wb").write(bytes(r))
# .isa files: a NaN weight with the checksum made right, or a flipped bit.
isa = open(isa_path, "rb").read()
for j in range(10):
    b = bytearray(isa)
    if j < 5:
        at = len(b) - 8 - 4 * rng.randrange(20)
        b[at:at + 4] = struct.pack("<f", float("nan"))
        b[-4:] = struct.pack("<I", zlib.crc32(bytes(b[:-4])))
    else:
        b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
    open(f"{w}/isa-{j}.isa", "wb").write(bytes(b))
EOF
for f in "$work"/st-*.safetensors; do
    d=$work/w-run
    rm -rf "$d"
    cp -r "$good" "$d"
    cp "$f" "$d/explore.safetensors"
    probe weights -- "$ISA" eval --run "$d" --policy explore --episodes 2
    probe weights -- "$ISA" export --run "$d" --policy explore --out "$d/p.isa"
done
for f in "$work"/isa-*.isa; do
    probe weights -- "$FW" run --policy "$f" --task shooting --episodes 2
done

# ---- 5. The smaller ones --------------------------------------------------------------------
echo "== smaller"
head -c 100000 /dev/zero | tr '\0' x > "$work/flag"
python3 - "$work" <<'EOF'
import random, sys
w = sys.argv[1]
rng = random.Random(5)
open(f"{w}/line.jsonl", "w").write("[" + "1" * 1_000_000 + "]\n")
open(f"{w}/range.jsonl", "w").write("[0, 99]\n")
open(f"{w}/utf8.jsonl", "wb").write(b"[0, \xff]\n")
open(f"{w}/scn-long.scn", "w").write("name = " + "x" * 10_000_000 + "\n")
for j in range(3):
    open(f"{w}/rand-{j}.bin", "wb").write(bytes(rng.randrange(256) if rng.randrange(16) else 10 for _ in range(4096)))
EOF
probe smaller -- "$ISA" render --task 3m --frame-ms 655360
probe smaller -- "$ISA" render --task 3m --frame-ms 5
probe smaller -- "$ISA" train --task navigation --seeds 0..2 --jobs 0
probe smaller -- "$ISA" scope --task navigation --seed 18446744073709551616
probe smaller -- "$ISA" eval --run "$good" --policy explore --episodes 0
probe smaller -- "$ISA" train --task "$(cat "$work/flag")"
probe smaller "$work/line.jsonl" -- "$ISA" replay --task shooting
probe smaller "$work/range.jsonl" -- "$ISA" replay --task shooting
probe smaller "$work/utf8.jsonl" -- "$ISA" replay --task shooting
probe smaller -- "$ISA" scripted --scenario "$work/scn-long.scn" --policy random --episodes 1
for j in 0 1 2; do
    probe smaller -- "$ISA" scripted --scenario "$work/rand-$j.bin" --policy random --episodes 1
    probe smaller "$work/rand-$j.bin" -- "$ISA" replay --task navigation
    for f in metrics.csv metrics.jsonl; do
        d=$work/m-run
        rm -rf "$d"
        cp -r "$good" "$d"
        rm -f "$d/running.json"
        cp "$work/rand-$j.bin" "$d/$f"
        probe smaller -- "$ISA" train --resume "$d" --no-progress
    done
done

# ---- The table ------------------------------------------------------------------------------
echo
echo "| category | bad inputs tried | clean errors | panics | hangs | crashes | garbage accepted | long errors |"
echo "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
tot=(0 0 0 0 0 0 0)
for c in "${cats[@]}"; do
    echo "| $c | ${tried[$c]} | ${clean[$c]} | ${panics[$c]} | ${hangs[$c]} | ${crashes[$c]} | ${garbage[$c]} | ${long[$c]} |"
    tot=($((tot[0] + tried[$c])) $((tot[1] + clean[$c])) $((tot[2] + panics[$c])) $((tot[3] + hangs[$c])) $((tot[4] + crashes[$c])) $((tot[5] + garbage[$c])) $((tot[6] + long[$c])))
done
echo "| all | ${tot[0]} | ${tot[1]} | ${tot[2]} | ${tot[3]} | ${tot[4]} | ${tot[5]} | ${tot[6]} |"
[ "${tot[0]}" = "${tot[1]}" ]
