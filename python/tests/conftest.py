"""Shared fixtures: the command-line tool these tests compare the binding with."""

import os
import pathlib
import subprocess

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def cli():
    """Run `fluoreg ARGS...` (the release binary `.ci/run` builds, or $FLUOREG_CLI)."""
    binary = pathlib.Path(os.environ.get("FLUOREG_CLI", REPO / "target" / "release" / "fluoreg"))
    if not binary.is_file():
        pytest.fail(f"no fluoreg binary at {binary}: run `cargo build --release` or set FLUOREG_CLI")

    def run(*args):
        done = subprocess.run([str(binary), *map(str, args)], capture_output=True, text=True)
        assert done.returncode == 0, f"fluoreg {' '.join(map(str, args))}: {done.stderr}"
        return done

    return run
