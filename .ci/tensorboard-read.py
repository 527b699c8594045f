"""Reads the event files `isa report` wrote with the tensorboard package's own reader and
checks every scalar against the run's metrics.csv (float32, as the events store them).
Usage: python tensorboard-read.py SWEEP_DIR REPORT_DIR."""
import csv
import pathlib
import sys

import numpy as np
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

sweep, report = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
checked = failed = 0
for events in sorted((report / "tensorboard").glob("*/*/seed-*/events.out.tfevents.*")):
    run = events.parent.relative_to(report / "tensorboard")
    acc = EventAccumulator(str(events.parent), size_guidance={"scalars": 0})
    acc.Reload()
    with open(sweep / run / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    tags = [c for c in rows[0] if c not in ("env_step", "phase")]
    ok = sorted(acc.Tags()["scalars"]) == sorted(tags)
    for tag in tags:
        got = [(e.step, e.value) for e in acc.Scalars(tag)]
        want = [(int(r["env_step"]), float(np.float32(r[tag]))) for r in rows]
        ok = ok and got == want
    checked += 1
    if not ok:
        failed += 1
        print(f"{run}: the event file does not hold metrics.csv's scalars", file=sys.stderr)
print(f"tensorboard: {checked - failed} of {checked} event files read back with metrics.csv's scalars")
sys.exit(1 if failed or checked == 0 else 0)
