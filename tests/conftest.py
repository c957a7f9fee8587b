"""Shared pytest fixtures: the reference data folder (fails under CI when absent, skips otherwise)."""
import os

import pytest

from fmhamil.mesh import find_data_dir


@pytest.fixture(scope="session")
def data_dir():
    d = find_data_dir(required=bool(os.environ.get("CI")))
    if d is None:
        pytest.skip("reference meshes (../shared/data) not found; set FMHAMIL_DATA to run these tests")
    return d
