"""Shared test set-up: DDS isolation per run, and an rclpy context fixture for in-process node tests."""
import itertools
import os

import pytest

# Parallel runs (other sessions, CI) must never talk to each other.
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('MPLBACKEND', 'Agg')

_counter = itertools.count()


def unique_domain_id() -> int:
    """A domain id in Fast DDS's valid range 1..200, different per test of this run and per process."""
    return 1 + (os.getpid() * 7 + next(_counter) * 13) % 200


@pytest.fixture
def ros_context():
    """A fresh rclpy Context on its own domain id; shut down after the test."""
    import rclpy
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=unique_domain_id())
    try:
        yield ctx
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)
