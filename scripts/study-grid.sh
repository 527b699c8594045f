#!/usr/bin/env bash
# Issue 19's study (host-trainer/README.md, "Sample efficiency on the grid tasks"), step by step:
#
#   scripts/study-grid.sh run SWEEP.toml RUNS_DIR     # isa sweep --local, resumable
#   scripts/study-grid.sh collect RUNS_DIR LABEL      # small outputs -> results/study-grid/{task}/LABEL
#   scripts/study-grid.sh report                      # isa report + isa plot from results/ alone
#
# `run` trains every run of a sweep file of results/study-grid/sweeps (two at a time, one
# update thread each, checkpoints every 100k env steps in RUNS_DIR, outside the checkout:
# the same command again continues it). `collect` copies each finished run's config.toml,
# metrics.csv, summary.json and scope.json (never a checkpoint or a policy) into
# results/study-grid/{task}/LABEL/seed-{s}, LABEL naming the variant (`isa` for the presets).
# `report` regenerates results/study-grid/report (the sample-efficiency table, the mean
# curves with their intervals, and per task one `isa plot` of the variants with its table)
# from those files alone.
set -euo pipefail
cd "$(dirname "$0")/.."
ISA=${ISA:-target/release/isa}
OUT=results/study-grid
case "${1:-}" in
run)
    [ $# -eq 3 ] || { echo "usage: $0 run SWEEP.toml RUNS_DIR" >&2; exit 2; }
    RAYON_NUM_THREADS=1 "$ISA" sweep "$2" --out "$3" --local --jobs "${JOBS:-2}" --threads 1 \
        --checkpoint-every 100000 --no-progress
    ;;
collect)
    [ $# -eq 3 ] || { echo "usage: $0 collect RUNS_DIR LABEL" >&2; exit 2; }
    n=0
    for run in "$2"/*/*/seed-*; do
        [ -f "$run/summary.json" ] || continue
        grep -q '"error": null' "$run/summary.json" || continue
        task=$(basename "$(dirname "$(dirname "$run")")")
        dest="$OUT/$task/$3/$(basename "$run")"
        mkdir -p "$dest"
        cp "$run"/{config.toml,metrics.csv,summary.json} "$dest/"
        [ -f "$run/scope.json" ] && cp "$run/scope.json" "$dest/"
        n=$((n + 1))
    done
    echo "$n finished runs of $2 into $OUT/*/$3"
    ;;
report)
    "$ISA" report "$OUT" --out "$OUT/report"
    for t in "$OUT"/*/; do
        task=$(basename "$t")
        case "$task" in report | sweeps) continue ;; esac
        "$ISA" plot "$t"*/ --smooth 1 --out "$OUT/report/curves-$task.png" \
            --title "$task: greedy test success rate, each variant's seeds" \
            > "$OUT/report/curves-$task.txt"
        # The README's pictures.
        cp "$OUT/report/$task.png" "docs/study-$task.png"
    done
    ;;
*)
    sed -n '2,15p' "$0" >&2
    exit 2
    ;;
esac
