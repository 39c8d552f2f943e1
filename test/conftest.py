"""Fixtures shared by the tests that start rclpy (helpers in ros_fixtures.py)."""

import pytest

from ros_fixtures import Ros


@pytest.fixture(scope='module')
def ros_session():
    """Give one rclpy context and spinning executor for a test module."""
    harness = Ros()
    yield harness
    harness.close()


@pytest.fixture
def ros(ros_session):
    """Give the module's ROS harness; the nodes a test started stop with it."""
    yield ros_session
    ros_session.remove_all()
