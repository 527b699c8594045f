#!/usr/bin/env bash
# The project's whole test suite: what CI runs and what a developer runs before pushing.
# Installs what it needs (the embedded targets of the pinned toolchain) and says what is
# missing otherwise. Usage: ./ci.sh
set -euo pipefail
cd "$(dirname "$0")"

step() { printf '\n==> %s\n' "$*"; }

# /dev/null must be the null device. A program that renames a file over it (as root) leaves a
# regular file that collects every '> /dev/null'; cargo gives its rustc probes /dev/null as
# stdin, and they then fail to compile that text ("failed to run rustc to learn about
# target-specific information"). Repaired here when run as root; checked again at the end.
null_device() { [ -c /dev/null ]; }
if ! null_device; then
    if [ "$(id -u)" = 0 ]; then
        echo "warning: /dev/null is not the null device (a regular file?); recreating it" >&2
        rm -f /dev/null && mknod -m 666 /dev/null c 1 3
    else
        echo "error: /dev/null is not the null device; as root: rm /dev/null; mknod -m 666 /dev/null c 1 3" >&2
        exit 1
    fi
fi

step "toolchain"
if ! command -v rustup >/dev/null; then
    echo "error: rustup is needed (the toolchain is pinned to 1.95.0 in rust-toolchain.toml)" >&2
    exit 1
fi
# Never 'rustup update': the current stable has no embedded targets (see README).
rustup target add thumbv7em-none-eabihf thumbv6m-none-eabi
rustup component add rustfmt clippy
rustc --version

step "format"
cargo fmt --all -- --check
(cd tests/firmware && cargo fmt -- --check)
(cd isa-python && cargo fmt -- --check)

step "clippy"
cargo clippy --workspace --all-targets -- -D warnings
(cd tests/firmware && cargo clippy --release --all-targets -- -D warnings)

step "tests (host)"
cargo test --workspace

step "fuzzing (bounded, about 30 s): the config loader, replay lines, scenarios, .isa files"
# A fixed-seed mutator over the corpus in host-trainer/tests/fuzz-corpus (each test 10 s on
# top of the corpus and the 300 mutations 'cargo test' played above; the inputs per second
# printed), and isa-core's .isa harness on 20,000 more files than the test run's.
FUZZ_SECONDS=10 timeout 120 cargo test -q -p host-trainer --test fuzz -- --nocapture
FUZZ_FILES=40000 timeout 120 cargo test -q -p isa-core --test fuzz -- --nocapture

step "isa-core feature sets"
cargo test -p isa-core --features defmt --lib
cargo build -p isa-core --no-default-features
cargo build -p isa-core --features std

step "isa-core on bare metal"
for target in thumbv7em-none-eabihf thumbv6m-none-eabi; do
    cargo build -p isa-core --no-default-features --target "$target"
    cargo build -p isa-core --no-default-features --features defmt --target "$target"
done

step "no-allocator link: isa-core and the cross-target cases in firmware images"
(cd tests/firmware && cargo build --release && cargo test --release --no-run)

step "cross-target cases on an emulated Cortex-M4 (QEMU mps2-an386)"
if ! command -v qemu-system-arm >/dev/null; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        apt-get update -qq && apt-get install -y -qq --no-install-recommends qemu-system-arm
    else
        echo "error: qemu-system-arm is missing; install it (Debian: apt-get install -y qemu-system-arm)" >&2
        exit 1
    fi
fi
(cd tests/firmware && cargo test --release)

step "defmt-print: decodes the agent images' defmt logs"
if ! command -v defmt-print >/dev/null; then
    # Built from crates.io (about 3 minutes on two cores), bounded in time.
    timeout 900 cargo install defmt-print --locked --version 1.2.0
fi
defmt-print --version

step "agents as firmware: the f32 agent on the emulated Cortex-M4, the int8 agent on the Cortex-M0 (QEMU microbit): the host's decisions, flash, RAM and instructions"
# Each image logs every decision and a summary through defmt; the runner decodes the log.
check_log() { # IMAGE DECISIONS LOG: the decoded log has every decision and no mismatch
    local n
    n=$(grep -c "decision [0-9]*: action [0-9]*$" <<<"$3" || true)
    if [ "$n" != "$2" ] || ! grep -q "$1 0: $2 decisions, 0 differ from the host's" <<<"$3"; then
        echo "$3" >&2
        echo "error: $1's decoded defmt log lacks its $2 decisions or has a mismatch" >&2
        exit 1
    fi
    grep "decisions, 0 differ" <<<"$3"
}
log=$(cd tests/firmware && cargo run -q --release --bin agent)
check_log agent 52 "$log"
log=$(cd tests/firmware && cargo run -q --release --target thumbv6m-none-eabi --bin agent-int8)
check_log agent-int8 52 "$log"
(cd tests/firmware && cargo build --release --target thumbv6m-none-eabi --bin refusals-int8)
tests/firmware/count-instructions.sh --all
# A bad policy file (f32 on the integer agent, another task, too large a network) is refused
# with its reason logged (defmt, decoded by the runner), exit code 3.
for case in "version:holds an f32 network" "task:was trained on" "size:this build holds at most"; do
    bad=${case%%:*} reason=${case#*:}
    set +e
    out=$(cd tests/firmware && ./qemu-run-m0.sh target/thumbv6m-none-eabi/release/refusals-int8 "$bad")
    rc=$?
    set -e
    echo "$out"
    if [ "$rc" != 3 ] || ! grep -q "agent-int8: refused: .*$reason" <<<"$out"; then
        echo "error: agent-int8 did not refuse the bad policy ($bad) for its reason" \
            "(\"$reason\"): exit code $rc" >&2
        exit 1
    fi
done

step "docs"
RUSTDOCFLAGS="-D warnings --cfg docsrs" cargo doc --workspace --no-deps

step "smoke: isa scope, a short isa train, isa bench, isa export, firmware-sim run and scripted"
cargo run --release -q -p host-trainer --bin isa -- scope --task navigation >/dev/null
rm -rf target/smoke-train
RAYON_NUM_THREADS=1 cargo run --release -q -p host-trainer --bin isa -- \
    train --task shooting --steps 12000 --out target/smoke-train --no-progress
test "$(wc -l < target/smoke-train/metrics.csv)" -ge 3
cargo run --release -q -p host-trainer --bin isa -- bench --task navigation --repeats 3 --threads 1,2
cargo run --release -q -p host-trainer --bin isa -- export --run target/smoke-train \
    --policy explore --out target/smoke-train/explore.isa
cargo run --release -q -p firmware-sim -- run --policy target/smoke-train/explore.isa \
    --task shooting --episodes 4 --drop 0.1
cargo run --release -q -p host-trainer --bin isa -- export --run target/smoke-train \
    --policy explore --quantize int8 --calibration-episodes 2 --out target/smoke-train/explore-int8.isa
cargo run --release -q -p firmware-sim -- run --policy target/smoke-train/explore-int8.isa \
    --task shooting --episodes 4
cargo run --release -q -p firmware-sim -- scripted --task 3m --policy focus-fire --episodes 4 \
    --drop 0.1 >/dev/null

step "isa scripted --all: isa-core's README table is what the code measures (about 3 s)"
cargo run --release -q -p host-trainer --bin isa -- scripted --all > target/scripted-table.md
awk '/^\| task \| policy \| auto_acquire/{on=1} on&&/^$/{exit} on' isa-core/README.md \
    | diff - target/scripted-table.md

step "Python package (isa-python): clippy, wheel, pytest (PettingZoo's API tests, isa replay, isa scope)"
# A venv of its own, everything from PyPI; the tests drive the release isa and firmware-sim
# binaries built above and the smoke run's exported policy.
if ! python3 -c 'import venv, ensurepip' 2>/dev/null; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        apt-get update -qq && apt-get install -y -qq --no-install-recommends python3 python3-venv
    else
        echo "error: python3 with venv is missing (Debian: apt-get install -y python3-venv)" >&2
        exit 1
    fi
fi
# Every package from PyPI at the version CI last ran green with (maturin's build too).
export PIP_CONSTRAINT="$PWD/.ci/constraints.txt"
venv="$PWD/target/py-venv"
rm -rf "$venv"
python3 -m venv "$venv"
"$venv/bin/pip" install -q --disable-pip-version-check numpy gymnasium pettingzoo mpe2 pytest
export CARGO_TARGET_DIR="$PWD/target/isa-python" PYO3_PYTHON="$venv/bin/python"
(cd isa-python && cargo clippy --release --all-targets -- -D warnings)
# As the README says: pip builds the wheel with maturin (its build backend) and installs it.
"$venv/bin/pip" install -q --disable-pip-version-check ./isa-python
unset CARGO_TARGET_DIR PYO3_PYTHON
ISA_BIN="$PWD/target/release/isa" FIRMWARE_SIM_BIN="$PWD/target/release/firmware-sim" \
    ISA_POLICY="$PWD/target/smoke-train/explore.isa" ISA_POLICY_TASK=shooting \
    timeout 600 "$venv/bin/python" -m pytest -q isa-python/tests

step "isa sweep --slurm on a real one-node Slurm cluster (installs slurm-wlm and munge as root)"
cargo build --release -q -p host-trainer --bin isa
.ci/slurm-test.sh target/release/isa

step "isa report's TensorBoard event files, read back by the tensorboard package (pip, in a venv)"
.ci/tensorboard-test.sh target/release/isa

if ! null_device; then
    echo "error: the suite replaced /dev/null (it is no longer the null device)" >&2
    exit 1
fi
echo
echo "ci.sh: all checks passed"
