"""``ibec3_node``: live calibration of an event camera while a person waves a checkerboard.

ROS glue around :class:`~ibec3_ros.live.LiveFeeder`, which does the work: the raw
subscription hands it serialized messages, its worker threads decode, window and
process them, and the node publishes what they produce (``~/iwe``, ``~/detections``),
reports ``~/status`` and serves ``~/calibrate`` and ``~/reset``. Every name is relative,
so namespaces and remapping work as usual.
"""

from __future__ import annotations

import signal
import sys
import threading
import time

import cv2
import rclpy
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter as RosParameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import CameraInfo as CameraInfoMsg
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from .config import PARAMETERS, Ibec3Config, load_defaults
from .runtime import keep_freed_memory
from .core.camera_info import resolve_url
from .draw import draw_window
from .core.iwe import normalize_to_uint8
from .errors import CameraInfoError, ConfigError
from .io.cdr import DVS_EVENT_ARRAY, EVENT_PACKET
from .live import LiveFeeder
from .ros_messages import camera_info_message, image_message, message_class

__all__ = ['Ibec3Node', 'main']

# The event subscription's depth: drivers send up to 1000 packets a second.
_EVENT_QOS_DEPTH = 1000
# How long ~/calibrate waits for the driver's SetCameraInfo answer.
_SET_CAMERA_INFO_TIMEOUT_S = 2.0


def _descriptor(name: str) -> ParameterDescriptor:
    """A parameter's ROS description: start-up ones read-only; floats accept integers
    (``-p window_s:=1``), which Ibec3Config converts and range-checks."""
    spec = PARAMETERS[name]
    desc = ParameterDescriptor(description=spec.description, read_only=not spec.runtime,
                               dynamic_typing=spec.kind is float)
    constraints = []
    if spec.choices:
        constraints.append('one of: ' + ', '.join(spec.choices))
    if not spec.runtime:
        constraints.append('read-only: set at start-up (--ros-args -p or a params file)')
    desc.additional_constraints = '; '.join(constraints)
    if spec.kind is float and spec.low is not None and spec.high is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                        to_value=float(spec.high), step=0.0)]
    if spec.kind is int and spec.low is not None and spec.high is not None:
        desc.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high),
                                           step=1)]
    return desc


class Ibec3Node(Node):
    """The live calibration node (name ``ibec3``)."""

    def __init__(self, **kwargs) -> None:
        super().__init__('ibec3', **kwargs)
        defaults = load_defaults()
        for name in PARAMETERS:
            try:
                self.declare_parameter(name, defaults[name], _descriptor(name))
            except ParameterException as err:   # a wrong type or range given at start-up
                spec = PARAMETERS[name]
                raise ConfigError(f'{name} must be {spec.kind.__name__} ({err})') from None
        values = {name: self.get_parameter(name).value for name in PARAMETERS}
        self.config = Ibec3Config(**values)
        self._output = resolve_url(self.config.camera_info_url, self.config.camera_name)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.feeder: LiveFeeder | None = None
        self._subscription = None
        self._stop = threading.Event()
        self._workers: list[threading.Thread] = []
        self._last_warning: dict[str, float] = {}

        # Reliable, shallow: rqt_image_view (reliable) and best-effort viewers both match.
        qos_img = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE,
                             history=HistoryPolicy.KEEP_LAST)
        self._pub_iwe = self.create_publisher(Image, '~/iwe', qos_img)
        self._pub_det = self.create_publisher(Image, '~/detections', qos_img)
        self._pub_status = self.create_publisher(DiagnosticArray, '~/status', 10)
        # Where rqt's Runtime Monitor and the diagnostic aggregators look.
        self._pub_diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self._pub_info = self.create_publisher(CameraInfoMsg, '~/camera_info', latched)
        # One executor thread does everything (see main); what takes long (calibrating,
        # waiting for the driver) runs in threads the service callbacks await. A callback
        # in progress holds its group: the services and the wake-up of the executor have
        # groups of their own, so the event subscription and the timers (the default
        # group) go on meanwhile, and a second call is answered at once.
        services = ReentrantCallbackGroup()
        self._calibrating = False   # only the executor thread reads and writes it
        self._wakeup = self.create_guard_condition(lambda: None,
                                                   callback_group=ReentrantCallbackGroup())
        self.create_service(Trigger, '~/calibrate', self._on_calibrate, callback_group=services)
        self.create_service(Trigger, '~/reset', self._on_reset, callback_group=services)
        self.create_service(Trigger, '~/save', self._on_save, callback_group=services)
        self._set_info_client = None
        if self.config.set_camera_info_service:
            from sensor_msgs.srv import SetCameraInfo
            self._set_info_client = self.create_client(
                SetCameraInfo, self.config.set_camera_info_service,
                callback_group=ReentrantCallbackGroup())
        self.create_timer(self.config.status_period_s, self._publish_status)
        self._resolve_timer = None
        self._setup_subscription()
        self.get_logger().info(
            f'waiting for events on {self.resolve_topic_name(self.config.event_topic)} '
            f'({self.config.event_type}); board {self.config.board_cols}x'
            f'{self.config.board_rows} inner corners, {self.config.square_size_m} m squares')

    # ------------------------------------------------------------------ subscription

    def _setup_subscription(self) -> None:
        wanted = self.config.event_type
        if wanted != 'auto' and self.config.event_qos != 'auto':
            self._subscribe(wanted, self.config.event_qos == 'reliable')
            return
        self._resolve_timer = self.create_timer(0.5, self._resolve_publisher)
        self._resolve_publisher()

    def _resolve_publisher(self) -> None:
        """Subscribe once a publisher appears: its type (``auto``) and its reliability.

        Like ROS's camera_calibration, the QoS follows the publishers: best effort (which
        matches everyone) unless every publisher is reliable, so that a reliable source
        such as a bag replay loses nothing.
        """
        if self._subscription is not None:
            return
        topic = self.resolve_topic_name(self.config.event_topic)
        infos = self.get_publishers_info_by_topic(topic)
        types = {info.topic_type for info in infos}
        wanted = self.config.event_type
        supported = [t for t in (DVS_EVENT_ARRAY, EVENT_PACKET)
                     if t in types and wanted in ('auto', t)]
        if not supported:
            if types:
                self._warn('type', f'{topic} has type {sorted(types)}; expected '
                           f'{wanted if wanted != "auto" else [DVS_EVENT_ARRAY, EVENT_PACKET]}')
            return
        if self.config.event_qos == 'auto':
            reliable = all(info.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                           for info in infos if info.topic_type == supported[0])
        else:
            reliable = self.config.event_qos == 'reliable'
        if self._subscribe(supported[0], reliable) and self._resolve_timer is not None:
            self._resolve_timer.cancel()

    def _subscribe(self, type_name: str, reliable: bool) -> bool:
        try:
            cls = message_class(type_name)
        except ImportError:
            self._warn('import', f'{type_name} is not installed (see README: interface '
                       'packages); cannot subscribe')
            return False
        qos = QoSProfile(depth=_EVENT_QOS_DEPTH, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE if reliable else
                         ReliabilityPolicy.BEST_EFFORT)
        self.feeder = LiveFeeder(self.config, type_name,
                                 ros_clock=lambda: self.get_clock().now().nanoseconds)
        self._workers = [threading.Thread(target=self.feeder.work, name=f'ibec3_worker{k}',
                                          args=(self._stop, self._publish_result,
                                                self._on_worker_error), daemon=True)
                         for k in range(self.config.worker_threads)]
        for worker in self._workers:
            worker.start()
        self._subscription = self.create_subscription(cls, self.config.event_topic,
                                                      self.feeder.push, qos, raw=True)
        self.get_logger().info(f'subscribed to {self._subscription.topic_name} as {type_name} '
                               f'({"reliable" if reliable else "best effort"})')
        return True

    # ------------------------------------------------------------------ outputs

    def _publish_result(self, result, window) -> None:
        stamp = rclpy.time.Time(nanoseconds=self.feeder.ros_time_ns(window.t_ref_ns)).to_msg()
        frame = self.config.frame_id
        if result.accepted and result.iwe is not None:
            self._pub_iwe.publish(image_message(normalize_to_uint8(result.iwe), 'mono8', stamp,
                                                frame))
        if self.config.publish_detections and self._pub_det.get_subscription_count() > 0:
            det = result.detection
            session = self.feeder.session
            events = window.events
            image = draw_window(result.iwe, shape=(events.height, events.width),
                                corners=None if det is None else det.corners,
                                cols=self.config.board_cols, rows=self.config.board_rows,
                                velocity_px_s=None if result.motion is None else
                                result.motion.velocity_px_s, window_s=self.config.window_s,
                                reason=result.reason,
                                coverage=session.coverage() if session else None)
            self._pub_det.publish(image_message(image, 'bgr8', stamp, frame))

    def _on_worker_error(self, err: Exception) -> None:
        self._warn('worker', f'worker error (counted, continuing): {err!r}')

    def _publish_status(self) -> None:
        """~/status and /diagnostics, as diagnostic_updater publishes: name, hardware id,
        level, message and values."""
        status = DiagnosticStatus()
        status.name = f'{self.get_fully_qualified_name().lstrip("/")}: event camera calibration'
        status.hardware_id = self.config.camera_name
        if self.feeder is None:
            status.level = DiagnosticStatus.OK
            status.message = 'waiting for events'
            status.values = [KeyValue(key='event_type', value='waiting for a publisher')]
        else:
            report = self.feeder.status()
            status.level = bytes([report.level])
            status.message = report.message
            status.values = [KeyValue(key=k, value=v) for k, v in report.values]
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.config.frame_id
        msg.status = [status]
        self._pub_status.publish(msg)
        self._pub_diagnostics.publish(msg)

    # ------------------------------------------------------------------ services

    async def _on_calibrate(self, request, response):
        """Calibrate in a thread of its own: the executor (one thread, which the event
        subscription needs every millisecond) goes on meanwhile."""
        if self.feeder is None:
            response.success, response.message = False, 'no events received yet'
            return response
        if self._calibrating:   # one call at a time, until the driver has answered too
            response.success = False
            response.message = 'a calibration is already running; try again when it has answered'
            return response
        self._calibrating = True
        try:
            outcome = await self._in_thread(self.feeder.calibrate, self._output,
                                            self.config.camera_name)
            response.success, response.message = outcome.success, outcome.message
            if not outcome.success:
                self.get_logger().warn(f'calibration refused: {outcome.message}')
                return response
            stamp = self.get_clock().now().to_msg()
            self._pub_info.publish(camera_info_message(outcome.info, stamp,
                                                       self.config.frame_id))
            if self._set_info_client is not None:
                response.message += '; ' + await self._in_thread(self._send_camera_info,
                                                                 outcome.info)
            self.get_logger().info('calibrated: ' + response.message)
            return response
        finally:
            self._calibrating = False

    def _in_thread(self, fn, *args) -> Future:
        """Run ``fn(*args)`` in a new thread; a future the executor can await."""
        future = Future()

        def run():
            try:
                future.set_result(fn(*args))
            except Exception as err:  # noqa: BLE001 - handed to the awaiting callback
                future.set_exception(err)
            self._wakeup.trigger()   # the executor may be waiting for something to do
        threading.Thread(target=run, name='ibec3_service', daemon=True).start()
        return future

    def _send_camera_info(self, info) -> str:
        """Send the result to the driver; wait a little for its answer (never for long).

        Runs in a thread of its own (:meth:`_in_thread`): the answer arrives through the
        executor, which is free meanwhile.
        """
        from sensor_msgs.srv import SetCameraInfo
        client = self._set_info_client
        name = self.config.set_camera_info_service
        if not client.service_is_ready():
            return f'{name} not available'
        req = SetCameraInfo.Request()
        req.camera_info = camera_info_message(info, self.get_clock().now().to_msg(),
                                              self.config.frame_id)
        future = client.call_async(req)
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        if not done.wait(_SET_CAMERA_INFO_TIMEOUT_S):
            future.add_done_callback(lambda f: self.get_logger().info(
                f'{name} answered late: {"accepted" if f.result().success else "refused"}'))
            return (f'{name} did not answer within {_SET_CAMERA_INFO_TIMEOUT_S:.0f} s (the '
                    'YAML is written; its answer will be logged)')
        res = future.result()
        return f'{name}: ' + ('accepted' if res.success else f'refused ({res.status_message})')

    async def _on_save(self, request, response):
        """Write calibrationdata.tar.gz beside the YAML (as camera_calibration's SAVE)."""
        if self.feeder is None:
            response.success, response.message = False, 'no events received yet'
            return response
        outcome = await self._in_thread(self.feeder.save, self._output, self.config.camera_name)
        response.success, response.message = outcome.success, outcome.message
        (self.get_logger().info if outcome.success else self.get_logger().warn)(
            'save: ' + outcome.message)
        return response

    def _on_reset(self, request, response):
        if self.feeder is not None:
            self.feeder.reset()
        response.success = True
        response.message = 'views cleared'
        return response

    # ------------------------------------------------------------------ parameters

    def _on_set_parameters(self, params: list[RosParameter]) -> SetParametersResult:
        changes = {}
        for p in params:
            spec = PARAMETERS.get(p.name)
            if spec is None:
                continue
            if not spec.runtime and p.value != getattr(self.config, p.name):
                return SetParametersResult(successful=False,
                                           reason=f'{p.name} takes effect at start-up only')
            changes[p.name] = p.value
        try:
            config = self.config.updated(**changes)
        except ConfigError as err:
            return SetParametersResult(successful=False, reason=str(err))
        self.config = config
        if self.feeder is not None:
            self.feeder.reconfigure(config)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ misc

    def _warn(self, key: str, text: str, period_s: float = 5.0) -> None:
        now = time.monotonic()
        if now - self._last_warning.get(key, -1e9) >= period_s:
            self._last_warning[key] = now
            self.get_logger().warn(text)

    def stop_worker(self, timeout_s: float = 1.5) -> None:
        self._stop.set()
        if self.feeder is not None:
            self.feeder.wake()
        deadline = time.monotonic() + timeout_s
        for worker in self._workers:
            worker.join(max(0.0, deadline - time.monotonic()))


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run ibec3_ros ibec3_node``.

    SIGINT and SIGTERM only set a flag. The executor spins in its own thread; on the
    flag this thread shuts the executor down, joins it and the worker, and destroys the
    node, so shutdown never races the executor (rclpy's own handlers would invalidate
    the context under a spinning executor).
    """
    keep_freed_memory()
    # One OpenCV thread: the worker is one thread by design and the other core belongs to
    # DDS and the camera driver; OpenCV's pool would only contend with them.
    cv2.setNumThreads(1)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    node = None
    # One thread: rclpy's multi-threaded executor hands each callback to a thread pool,
    # which costs so much per message that it received an eighth of a 1 kHz packet
    # stream here (measured: 1293 of 10001 packets; the single-threaded one, all).
    executor = SingleThreadedExecutor()
    spinner = None
    code = 0
    try:
        node = Ibec3Node()
        executor.add_node(node)
        spinner = threading.Thread(target=executor.spin, name='ibec3_executor', daemon=True)
        spinner.start()
        while not stop.wait(0.2) and spinner.is_alive():
            pass
    except (ConfigError, CameraInfoError) as err:
        # A wrong parameter is the user's to fix: one line saying which, no traceback.
        print(f'ibec3_node: {err}', file=sys.stderr, flush=True)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):  # pragma: no cover - SIGINT only
        pass                # sets `stop` here; these come only from an embedding process
    finally:
        if node is not None:
            node.stop_worker()
        executor.shutdown(timeout_sec=1.0)
        if spinner is not None:
            spinner.join(1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    if code:
        sys.exit(code)


if __name__ == '__main__':
    main()
