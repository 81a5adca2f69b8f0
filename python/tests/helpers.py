"""Helpers of the Python tests."""

import subprocess

import numpy as np
import pytest


def bits(a):
    a = np.ascontiguousarray(a)
    return a.view({1: np.uint8, 4: np.uint32, 8: np.uint64}[a.dtype.itemsize])


def assert_bits_equal(got, want, what):
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape, f"{what}: shape {got.shape} != {want.shape}"
    assert got.dtype == want.dtype, f"{what}: dtype {got.dtype} != {want.dtype}"
    assert np.array_equal(bits(got), bits(want)), f"{what}: {got} != {want}"


def run_cli(cli, *args, cwd):
    """Runs `qshape args...` in cwd; fails the test with its output if it fails."""
    result = subprocess.run([str(cli), *map(str, args)], cwd=cwd, capture_output=True, text=True)
    if result.returncode != 0:
        pytest.fail(f"qshape {' '.join(map(str, args))} exited with {result.returncode}:\n"
                    f"{result.stdout}{result.stderr}")
    return result.stdout
