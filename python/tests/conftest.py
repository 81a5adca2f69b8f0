"""Fixtures of the Python tests: the programs they run and the data directory.

ctest sets QSHAPE_CLI (the qshape program), QSHAPE_VEC_TRACE (the C++ side of
the bit-for-bit comparisons, python/tests/vec_trace.cpp) and QSHAPE_DATA_DIR;
run by hand with PYTHONPATH=build/python, they are found in the build tree.
"""

import os
import pathlib

import pytest

import qshape

BUILD_DIR = pathlib.Path(qshape.__file__).resolve().parents[2]  # build/python/qshape/__init__.py
REPO_DIR = pathlib.Path(__file__).resolve().parents[2]


def _program(variable, default):
    path = pathlib.Path(os.environ.get(variable) or default)
    if not path.is_file():
        pytest.fail(f"{path} is missing (build it, or set {variable})")
    return path


@pytest.fixture(scope="session")
def cli():
    return _program("QSHAPE_CLI", BUILD_DIR / "qshape")


@pytest.fixture(scope="session")
def vec_trace():
    return _program("QSHAPE_VEC_TRACE", BUILD_DIR / "python" / "qshape_vec_trace")


@pytest.fixture(scope="session")
def data_dir():
    return pathlib.Path(os.environ.get("QSHAPE_DATA_DIR") or REPO_DIR / "data")
