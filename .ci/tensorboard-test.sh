#!/usr/bin/env bash
# `isa report`'s TensorBoard event files read back by the `tensorboard` Python package's
# own event reader: a tiny local sweep, its report, then .ci/tensorboard-read.py compares
# every scalar of every event file with the run's metrics.csv. Installs tensorboard into a
# virtual environment of its own (pip, at most 10 minutes).
# Usage: .ci/tensorboard-test.sh PATH/TO/isa
set -euo pipefail
[ $# -eq 1 ] || { echo "usage: $0 PATH/TO/isa" >&2; exit 2; }
ISA=$(realpath "$1")
HERE=$(cd "$(dirname "$0")" && pwd)
command -v python3 >/dev/null || { echo "error: python3 is needed (Debian: apt-get install -y python3-venv)" >&2; exit 1; }
D=$(mktemp -d /tmp/isa-tensorboard.XXXXXX)
trap 'rm -rf "$D"' EXIT
python3 -m venv "$D/venv" || { echo "error: python3 -m venv failed (Debian: apt-get install -y python3-venv)" >&2; exit 1; }
# Pinned as in the rest of CI (ci.sh exports the same file).
export PIP_CONSTRAINT="${PIP_CONSTRAINT:-$HERE/constraints.txt}"
timeout 600 "$D/venv/bin/pip" install -q tensorboard
cat > "$D/sweep.toml" <<'TOML'
tasks = ["navigation", "shooting"]
algos = ["isa", "ippo"]
seeds = [0, 1]
steps = 6000
[config]
scope_transitions = 300
test_interval = 1000
TOML
"$ISA" sweep "$D/sweep.toml" --local --jobs 2 --out "$D/sweep" --no-progress >/dev/null
"$ISA" report "$D/sweep" --out "$D/report" --reps 2000 >/dev/null
"$D/venv/bin/python" "$HERE/tensorboard-read.py" "$D/sweep" "$D/report"
