"""The node's glue in this process (one private rclpy context, no other node): the
branches the multi-process tests cannot steer, such as a missing message package, a
failing service thread, a refused parameter combination and the answers before any
event."""

from __future__ import annotations

import threading

import pytest
import rclpy
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from ibec3_ros import node as node_module


@pytest.fixture
def ros_node():
    context = rclpy.Context()
    rclpy.init(context=context, args=['--ros-args', '-r', '__ns:=/inprocess', '-p',
                                      'event_topic:=/inprocess/none'])
    node = node_module.Ibec3Node(context=context)
    try:
        yield node
    finally:
        node.stop_worker()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def _answer(coroutine):
    """Run a service coroutine that does not await (the answers before any event)."""
    with pytest.raises(StopIteration) as done:
        coroutine.send(None)
    return done.value.value


def test_services_before_any_event(ros_node):
    for handler in (ros_node._on_calibrate, ros_node._on_save):
        response = _answer(handler(Trigger.Request(), Trigger.Response()))
        assert response.success is False and response.message == 'no events received yet'
    response = ros_node._on_reset(Trigger.Request(), Trigger.Response())
    assert response.success and response.message == 'views cleared'


def test_a_refused_combination_of_parameters_at_run_time(ros_node):
    result = ros_node._on_set_parameters([Parameter('ready_views', value=5)])
    assert not result.successful and 'ready_views must be at least min_views' in result.reason
    result = ros_node._on_set_parameters([Parameter('board_cols', value=9)])
    assert not result.successful and 'start-up only' in result.reason
    assert ros_node._on_set_parameters([Parameter('min_views', value=12),
                                        Parameter('not_ours', value=1)]).successful
    assert ros_node.config.min_views == 12


def test_a_missing_message_package_is_a_warning_not_a_crash(ros_node, monkeypatch):
    def missing(type_name):
        raise ImportError(f'no module for {type_name}')
    monkeypatch.setattr(node_module, 'message_class', missing)
    warnings = []
    monkeypatch.setattr(ros_node, '_warn', lambda key, text, period_s=5.0: warnings.append(text))
    assert ros_node._subscribe('dvs_msgs/msg/EventArray', True) is False
    assert ros_node.feeder is None and 'is not installed' in warnings[0]


def test_a_failing_service_thread_hands_its_error_to_the_caller(ros_node):
    def fails():
        raise OSError('disk full')
    future = ros_node._in_thread(fails)
    done = threading.Event()
    future.add_done_callback(lambda _: done.set())
    assert done.wait(10)
    assert isinstance(future.exception(), OSError)


def test_status_before_any_event_names_the_node_and_camera(ros_node, monkeypatch):
    sent = []
    monkeypatch.setattr(ros_node._pub_diagnostics, 'publish', sent.append)
    ros_node._publish_status()
    (status,) = sent[0].status
    assert status.name == 'inprocess/ibec3: event camera calibration'
    assert status.hardware_id == 'event_camera' and status.message == 'waiting for events'
    assert sent[0].header.frame_id == 'camera'
