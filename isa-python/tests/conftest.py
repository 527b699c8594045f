"""Shared fixtures: the `isa` and `firmware-sim` binaries of the checkout (release builds,
as `ci.sh` makes them; `ISA_BIN` / `FIRMWARE_SIM_BIN` point elsewhere)."""

import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _binary(env_var, name):
    path = pathlib.Path(os.environ.get(env_var, ROOT / "target" / "release" / name))
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} is missing: build it (cargo build --release -p ...) or set {env_var}"
        )
    return path


@pytest.fixture(scope="session")
def isa_bin():
    return _binary("ISA_BIN", "isa")


@pytest.fixture(scope="session")
def firmware_sim_bin():
    return _binary("FIRMWARE_SIM_BIN", "firmware-sim")


def run(args, stdin=None):
    """Runs a command; its stdout, or an assertion error with its stderr."""
    done = subprocess.run(
        [str(a) for a in args], input=stdin, capture_output=True, text=stdin is not None
    )
    assert done.returncode == 0, f"{args} failed:\n{done.stderr}"
    return done.stdout
