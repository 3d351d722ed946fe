"""Shared fixtures: every kernel test runs on "cpu", and on "cuda" where one is present."""

import os

import pytest
import warp as wp

wp.config.log_level = wp.LOG_WARNING
wp.init()

DEVICES = ["cpu"] + (["cuda"] if wp.is_cuda_available() else [])
if os.environ.get("BEINGS_TEST_DEVICES"):
    DEVICES = os.environ["BEINGS_TEST_DEVICES"].split(",")


@pytest.fixture(params=DEVICES)
def device(request) -> str:
    return request.param


@pytest.fixture
def one_device() -> str:
    """One device for tests that need any (CPU in CI; the GPU where CPU kernels cannot compile)."""
    return DEVICES[0]


requires_cpu = pytest.mark.skipif("cpu" not in DEVICES, reason="CPU kernels are not enabled here")
