#!/usr/bin/env bash
# `isa sweep --slurm` on a real one-node Slurm cluster started here (Debian's packages, no
# systemd): installs slurm-wlm and munge when run as root (and says what is missing
# otherwise), writes a slurm.conf for localhost in a temporary folder,
# starts munged (unless one already answers), slurmctld and slurmd on ports of their own,
# submits a sweep of 2 tasks x 2 seeds, cancels one element mid-run and requeues it
# (`scontrol requeue`), waits, and checks that every run finished and that every run's
# metrics equal those of the same sweep run locally (the requeued run resumed from its
# checkpoint). Stops the daemons it started by their pid files, whatever happens.
# Usage: .ci/slurm-test.sh PATH/TO/isa   (under a minute on 2 idle cores, 2-3 when loaded)
set -euo pipefail
[ $# -eq 1 ] || { echo "usage: $0 PATH/TO/isa" >&2; exit 2; }
ISA=$(realpath "$1")

missing=()
for c in munged munge unmunge slurmctld slurmd sbatch squeue scontrol sinfo; do
    command -v "$c" >/dev/null || missing+=("$c")
done
if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
            slurm-wlm munge >/dev/null
    else
        echo "error: the Slurm test needs ${missing[*]}: install Debian's slurm-wlm and munge" \
             "(apt-get install -y slurm-wlm munge, as root)" >&2
        exit 1
    fi
fi
if [ "$(id -u)" != 0 ]; then
    echo "error: the one-node cluster runs slurmctld and slurmd as root (SlurmUser=root):" \
         "run this test as root" >&2
    exit 1
fi

D=$(mktemp -d /tmp/isa-slurm.XXXXXX)
mkdir -p "$D/state" "$D/spool" "$D/log"
cleanup() {
    local f
    # Our jobs first (their steps and isa processes), then the daemons.
    if [ -n "${JOB:-}" ]; then
        scancel "$JOB" 2>/dev/null || true
        for _ in $(seq 30); do [ -z "$(squeue -h -j "$JOB" 2>/dev/null)" ] && break; sleep 0.5; done
    fi
    for f in "$D/slurmd.pid" "$D/slurmctld.pid" "$D/munged.pid"; do
        if [ -s "$f" ]; then kill "$(cat "$f")" 2>/dev/null || true; fi
    done
    sleep 1
    for f in "$D/slurmd.pid" "$D/slurmctld.pid" "$D/munged.pid"; do
        if [ -s "$f" ] && kill -0 "$(cat "$f")" 2>/dev/null; then kill -9 "$(cat "$f")" || true; fi
    done
    rm -rf "$D"
}
trap cleanup EXIT
fail() {
    echo "slurm test failed: $*" >&2
    echo "--- slurmctld log (tail)"; tail -20 "$D/log/ctld.log" 2>/dev/null || true
    echo "--- slurmd log (tail)"; tail -20 "$D/log/d.log" 2>/dev/null || true
    for f in "$D"/sweep/slurm/*.out; do [ -f "$f" ] && { echo "--- $f"; tail -20 "$f"; }; done
    exit 1
}

# munge: reuse a daemon that already answers, else start one of ours.
if ! munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
    [ -f /etc/munge/munge.key ] || fail "no /etc/munge/munge.key (the munge package makes it)"
    mkdir -p /run/munge && chown munge:munge /run/munge 2>/dev/null || true
    munged --force --pid-file="$D/munged.pid" 2>"$D/log/munged.err" \
        || fail "munged did not start: $(cat "$D/log/munged.err")"
    for _ in $(seq 50); do munge -n 2>/dev/null | unmunge >/dev/null 2>&1 && break; sleep 0.1; done
    munge -n | unmunge >/dev/null || fail "munge does not answer"
fi

H=$(hostname -s)
# Ports of our own, so as not to meet another cluster on this machine.
PORT=$((17000 + RANDOM % 2000))
cat > "$D/slurm.conf" <<CONF
ClusterName=isatest
SlurmctldHost=$H(127.0.0.1)
SlurmctldPort=$PORT
SlurmdPort=$((PORT + 2000))
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$D/state
SlurmdSpoolDir=$D/spool
SlurmctldPidFile=$D/slurmctld.pid
SlurmdPidFile=$D/slurmd.pid
SlurmctldLogFile=$D/log/ctld.log
SlurmdLogFile=$D/log/d.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
JobAcctGatherType=jobacct_gather/none
KillWait=10
NodeName=$H NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=debug Nodes=$H Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF=$D/slurm.conf
slurmctld -f "$SLURM_CONF" || fail "slurmctld did not start"
slurmd -f "$SLURM_CONF" || fail "slurmd did not start"
for _ in $(seq 60); do sinfo -h -o %T 2>/dev/null | grep -q idle && break; sleep 0.5; done
sinfo -h -o %T | grep -q idle || fail "the node is not idle: $(sinfo 2>&1)"
echo "one-node cluster up: $(sinfo -h)"

# The sweep: 2 tasks x 2 seeds, short budgets (a shorter scope phase), a checkpoint every
# 1,000 env steps.
cat > "$D/sweep.toml" <<'TOML'
tasks = ["navigation", "shooting"]
seeds = [0, 1]
steps = 16000
[config]
scope_transitions = 500
test_interval = 1000
TOML
"$ISA" sweep "$D/sweep.toml" --slurm --out "$D/sweep" --checkpoint-every 1000 \
    | tee "$D/submit.txt"
JOB=$(sed -n 's/^submitted job \([0-9]*\) .*/\1/p' "$D/submit.txt")
[ -n "$JOB" ] || fail "no job id in isa sweep's output"

# Cancel element 0 mid-run (a checkpoint written, no summary yet) and requeue it.
RUN0="$D/sweep/navigation/isa/seed-0"
for _ in $(seq 600); do
    if [ -f "$RUN0/checkpoint.safetensors" ] && [ ! -f "$RUN0/summary.json" ] \
        && [ "$(wc -l < "$RUN0/metrics.csv" 2>/dev/null || echo 0)" -ge 3 ]; then
        break
    fi
    sleep 0.1
done
[ ! -f "$RUN0/summary.json" ] || fail "element 0 finished before it could be requeued"
[ -f "$RUN0/checkpoint.safetensors" ] || fail "element 0 wrote no checkpoint within 60 s"
scontrol requeue "${JOB}_0" || fail "scontrol requeue ${JOB}_0 failed"
echo "[${SECONDS}s] requeued ${JOB}_0 at $(tail -1 "$RUN0/metrics.csv" | cut -d, -f1) env steps"
# A requeued job waits for a begin time two minutes on; start it as soon as it is pending.
for _ in $(seq 120); do
    state=$(squeue -h -j "${JOB}_0" -o "%T %r" 2>/dev/null || true)
    case "$state" in
        "PENDING BeginTime") scontrol update JobId="${JOB}_0" StartTime=now ;;
        RUNNING*|"") break ;;
    esac
    sleep 0.25
done
echo "[${SECONDS}s] element 0 after the requeue: ${state:-done}"

# Wait (at most 5 minutes) until Slurm holds none of the sweep's elements.
for _ in $(seq 300); do
    [ -z "$(squeue -h -j "$JOB" 2>/dev/null)" ] && break
    sleep 1
done
[ -z "$(squeue -h -j "$JOB")" ] || fail "the sweep's job is still queued after 5 minutes: $(squeue)"
echo "[${SECONDS}s] the Slurm sweep is over"
"$ISA" sweep status "$D/sweep" | tee "$D/status.txt"
grep -q "^4 runs: 4 done$" "$D/status.txt" || fail "not every run is done"
OUT0=$(ls "$D"/sweep/slurm/"${JOB}"_0.out)
grep -q "interrupted at env step" "$OUT0" || fail "element 0 was not interrupted mid-run ($OUT0)"
grep -q "resuming from" "$OUT0" || fail "element 0 did not resume from its checkpoint ($OUT0)"

# The same sweep here, uninterrupted: the same metrics, run for run (but sps, wall time).
"$ISA" sweep "$D/sweep.toml" --local --jobs 2 --out "$D/local" --checkpoint-every 1000 \
    --no-progress >/dev/null
echo "[${SECONDS}s] the local sweep is over"
drop_sps() {
    awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) if ($i == "sps") s = i }
             { out = ""; for (i = 1; i <= NF; i++) if (i != s) out = out (out == "" ? "" : ",") $i; print out }' "$1"
}
for run in navigation/isa/seed-0 navigation/isa/seed-1 shooting/isa/seed-0 shooting/isa/seed-1; do
    cmp <(drop_sps "$D/sweep/$run/metrics.csv") <(drop_sps "$D/local/$run/metrics.csv") \
        || fail "$run: the Slurm run's metrics differ from the local run's"
done
echo "slurm test: 4 runs done on Slurm, element 0 requeued mid-run and resumed;" \
     "every run's metrics equal the local sweep's"
