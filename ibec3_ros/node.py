"""``ibec3_node``: live calibration of an event camera while a person waves a checkerboard.

Subscribes (raw, best effort) to the driver's event stream, cuts it into sliding
windows in a worker thread, runs the IBEC3 pipeline, shows what it accepts on
``~/iwe`` and ``~/detections``, reports progress on ``~/status`` and writes the
camera_info YAML when ``~/calibrate`` is called. Every name is relative, so
namespaces and remapping work as usual.

Callbacks only append serialized messages to a bounded buffer; the worker decodes,
windows and processes. When the worker falls behind, the oldest pending windows are
dropped and counted; memory stays bounded and the executor is never blocked.
"""

from __future__ import annotations

from collections import deque
import os
from pathlib import Path
import signal
import threading
import time

import cv2
import numpy as np
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter as RosParameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import CameraInfo as CameraInfoMsg
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from .config import PARAMETERS, Ibec3Config, load_defaults
from .core._allocator import keep_freed_memory
from .core.camera_info import CameraInfo, write_camera_info
from .core.draw import draw_window
from .core.events import WindowCutter
from .core.iwe import normalize_to_uint8
from .core.pipeline import CalibrationSession, WindowResult
from .errors import CalibrationError, CameraInfoError, ConfigError
from .io.cdr import DVS_EVENT_ARRAY, EVENT_PACKET
from .io.decode import EventStreamDecoder

__all__ = ['Ibec3Node', 'main']

# Bytes per event of each message type, to bound the raw buffer by an event count.
_BYTES_PER_EVENT = {DVS_EVENT_ARRAY: 16, EVENT_PACKET: 4}


def _message_class(type_name: str):
    """The rclpy message class of a supported event type (ImportError if not installed)."""
    if type_name == DVS_EVENT_ARRAY:
        from dvs_msgs.msg import EventArray
        return EventArray
    if type_name == EVENT_PACKET:
        from event_camera_msgs.msg import EventPacket
        return EventPacket
    raise ValueError(f'unsupported event type {type_name}')


def _descriptor(name: str) -> ParameterDescriptor:
    spec = PARAMETERS[name]
    desc = ParameterDescriptor(description=spec.description,
                               read_only=False)
    if spec.choices:
        desc.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    if not spec.runtime:
        desc.additional_constraints = (desc.additional_constraints + '; ' if
                                       desc.additional_constraints else '') + \
            'takes effect at start-up'
    if spec.kind is float and spec.low is not None and spec.high is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                        to_value=float(spec.high), step=0.0)]
    if spec.kind is int and spec.low is not None and spec.high is not None:
        desc.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high),
                                           step=1)]
    return desc


def image_message(array: np.ndarray, encoding: str, stamp, frame_id: str) -> Image:
    """A sensor_msgs/Image from a uint8 array (mono8 or bgr8), without cv_bridge."""
    msg = Image()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(array.shape[0]), int(array.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(array.strides[0])
    msg.data = np.ascontiguousarray(array).tobytes()
    return msg


def camera_info_message(info: CameraInfo, stamp, frame_id: str) -> CameraInfoMsg:
    msg = CameraInfoMsg()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    cam = info.camera
    msg.width, msg.height = cam.width, cam.height
    msg.distortion_model = cam.model
    msg.d = [float(v) for v in cam.D]
    msg.k = [float(v) for v in cam.K.ravel()]
    msg.r = [float(v) for v in info.R.ravel()]
    msg.p = [float(v) for v in info.P.ravel()]
    return msg


class _RateCounter:
    """Events per second over a sliding few seconds."""

    def __init__(self, span_s: float = 2.0) -> None:
        self.span_s = span_s
        self.samples: deque[tuple[float, int]] = deque()

    def add(self, count: int) -> None:
        now = time.monotonic()
        self.samples.append((now, count))
        while self.samples and now - self.samples[0][0] > self.span_s:
            self.samples.popleft()

    def rate(self) -> float:
        if len(self.samples) < 2:
            return 0.0
        span = self.samples[-1][0] - self.samples[0][0]
        return sum(c for _, c in list(self.samples)[1:]) / span if span > 0 else 0.0


class Ibec3Node(Node):
    """The live calibration node (name ``ibec3``)."""

    def __init__(self, **kwargs) -> None:
        super().__init__('ibec3', **kwargs)
        defaults = load_defaults()
        for name in PARAMETERS:
            self.declare_parameter(name, defaults[name], _descriptor(name))
        values = {name: self.get_parameter(name).value for name in PARAMETERS}
        try:
            self.config = Ibec3Config(**values)
        except ConfigError as err:
            self.get_logger().fatal(f'invalid parameters: {err}')
            raise
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._lock = threading.Lock()
        self._raw: deque[tuple[int, bytes]] = deque()
        self._raw_bytes = 0
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._session: CalibrationSession | None = None
        self._decoder: EventStreamDecoder | None = None
        self._cutter = WindowCutter(self.config.window_s, self.config.window_overlap)
        self._pending_windows: deque = deque()
        self._counters = {'messages_received': 0, 'messages_dropped': 0, 'windows_received': 0,
                          'windows_dropped': 0, 'events_dropped': 0, 'worker_errors': 0}
        self._latencies_ms: deque[float] = deque(maxlen=200)
        self._process_ms: deque[float] = deque(maxlen=200)
        self._event_rate = _RateCounter()
        self._subscription = None
        self._event_type: str | None = None
        self._last_warning: dict[str, float] = {}

        # Reliable, shallow: rqt_image_view (reliable) and best-effort viewers both match.
        qos_img = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE,
                             history=HistoryPolicy.KEEP_LAST)
        self._pub_iwe = self.create_publisher(Image, '~/iwe', qos_img)
        self._pub_det = self.create_publisher(Image, '~/detections', qos_img)
        self._pub_status = self.create_publisher(DiagnosticArray, '~/status', 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self._pub_info = self.create_publisher(CameraInfoMsg, '~/camera_info', latched)
        services = ReentrantCallbackGroup()
        self.create_service(Trigger, '~/calibrate', self._on_calibrate, callback_group=services)
        self.create_service(Trigger, '~/reset', self._on_reset, callback_group=services)
        self._set_info_client = None
        if self.config.set_camera_info_service:
            from sensor_msgs.srv import SetCameraInfo
            self._set_info_client = self.create_client(
                SetCameraInfo, self.config.set_camera_info_service, callback_group=services)
        self._timer_group = MutuallyExclusiveCallbackGroup()
        self.create_timer(self.config.status_period_s, self._publish_status,
                          callback_group=self._timer_group)
        self._resolve_timer = None
        self._setup_subscription()
        # Workers: each drains the buffer (one at a time) and processes windows. numpy and
        # OpenCV release the GIL in their loops, so on real cores more workers help; on
        # this project's machine (two vCPUs on one core) one is fastest, the default.
        self._drain_lock = threading.Lock()
        self._workers = [threading.Thread(target=self._work, name=f'ibec3_worker{k}',
                                          daemon=True)
                         for k in range(self.config.worker_threads)]
        for worker in self._workers:
            worker.start()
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
        self._resolve_timer = self.create_timer(0.5, self._resolve_publisher,
                                                callback_group=self._timer_group)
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
            cls = _message_class(type_name)
        except ImportError:
            self._warn('import', f'{type_name} is not installed (see README: interface '
                       'packages); cannot subscribe')
            return False
        qos = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE if reliable else
                         ReliabilityPolicy.BEST_EFFORT)
        self._event_type = type_name
        self._decoder = EventStreamDecoder(type_name, width=self.config.sensor_width,
                                           height=self.config.sensor_height)
        self._subscription = self.create_subscription(cls, self.config.event_topic,
                                                      self._on_events, qos, raw=True)
        self.get_logger().info(f'subscribed to {self._subscription.topic_name} as {type_name} '
                               f'({"reliable" if reliable else "best effort"})')
        return True

    def _on_events(self, data: bytes) -> None:
        """Only buffer: decoding and processing happen in the worker."""
        now = time.monotonic_ns()
        cfg = self.config
        limit_bytes = cfg.buffer_max_events * _BYTES_PER_EVENT.get(self._event_type, 8)
        with self._lock:
            self._raw.append((now, data))
            self._raw_bytes += len(data)
            self._counters['messages_received'] += 1
            while self._raw and (self._raw_bytes > limit_bytes or
                                 now - self._raw[0][0] > cfg.buffer_max_s * 1e9):
                _, old = self._raw.popleft()
                self._raw_bytes -= len(old)
                self._counters['messages_dropped'] += 1
        self._wake.set()

    # ------------------------------------------------------------------ worker

    def _work(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(0.1)
            self._wake.clear()
            try:
                self._drain_raw()
                while not self._stop.is_set():
                    with self._lock:
                        if not self._pending_windows:
                            break
                        window = self._pending_windows.popleft()
                        more = bool(self._pending_windows)
                    if more:
                        self._wake.set()  # let another worker take the next one
                    self._process(window)
                    self._drain_raw()
            except Exception as err:  # never let the worker die: count and keep going
                self._counters['worker_errors'] += 1
                self._warn('worker', f'worker error (counted, continuing): {err!r}')

    def _drain_raw(self) -> None:
        if not self._drain_lock.acquire(blocking=False):
            return  # another worker is draining: it will queue the windows
        try:
            self._drain_raw_locked()
        finally:
            self._drain_lock.release()

    def _drain_raw_locked(self) -> None:
        with self._lock:
            raw = list(self._raw)
            self._raw.clear()
            self._raw_bytes = 0
        if not raw or self._decoder is None:
            return
        cfg = self.config
        for batch in self._decoder.decode_many([data for _, data in raw]):
            self._event_rate.add(len(batch))
            if self._session is None:
                self._session = CalibrationSession(cfg, batch.width, batch.height)
            elif (batch.width, batch.height) != (self._session.width, self._session.height):
                self._warn('size', f'sensor size changed to {batch.width}x{batch.height}; '
                           'ignoring those events')
                continue
            windows = self._cutter.push(batch)
            if self._cutter.pending_events > cfg.buffer_max_events:
                last = batch.t0_ns + int(batch.t[-1] * 1e9)
                dropped = self._cutter.drop_before(last - int(cfg.buffer_max_s * 1e9))
                self._counters['events_dropped'] += dropped
            with self._lock:
                self._counters['windows_received'] += len(windows)
                self._pending_windows.extend(windows)
                while len(self._pending_windows) > cfg.max_pending_windows:
                    self._pending_windows.popleft()
                    self._counters['windows_dropped'] += 1

    def _process(self, window) -> None:
        session = self._session
        if session is None:
            return
        start = time.perf_counter()
        result = session.process(window)
        self._process_ms.append(1e3 * (time.perf_counter() - start))
        end_ns = window.events.t0_ns + int(round(window.t_end * 1e9))
        stamp = rclpy.time.Time(nanoseconds=window.t_ref_ns).to_msg()
        if result.accepted and result.iwe is not None:
            self._pub_iwe.publish(image_message(normalize_to_uint8(result.iwe), 'mono8', stamp,
                                                self.config.camera_name))
        now_ns = self.get_clock().now().nanoseconds
        if abs(now_ns - end_ns) < 60e9:  # only meaningful for live (ROS-time) streams
            self._latencies_ms.append((now_ns - end_ns) * 1e-6)
        if self.config.publish_detections and self._pub_det.get_subscription_count() > 0:
            self._pub_det.publish(image_message(self._detection_image(result), 'bgr8', stamp,
                                                self.config.camera_name))

    def _detection_image(self, result: WindowResult) -> np.ndarray:
        det = result.detection
        return draw_window(result.iwe, corners=None if det is None else det.corners,
                           cols=self.config.board_cols, rows=self.config.board_rows,
                           velocity_px_s=None if result.motion is None else
                           result.motion.velocity_px_s, window_s=self.config.window_s,
                           reason=result.reason,
                           coverage=self._session.coverage() if self._session else None)

    # ------------------------------------------------------------------ status

    def _publish_status(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        status = DiagnosticStatus()
        status.name = f'{self.get_name()}: event camera calibration'
        status.hardware_id = self.config.camera_name
        values: list[tuple[str, str]] = []
        session = self._session
        with self._lock:
            counters = dict(self._counters)
            pending = len(self._pending_windows)
        dec = self._decoder
        values.append(('event_type', self._event_type or 'waiting for a publisher'))
        values.append(('event_rate_hz', f'{self._event_rate.rate():.0f}'))
        for key, value in counters.items():
            values.append((key, str(value)))
        values.append(('windows_pending', str(pending)))
        if dec is not None:
            c = dec.counters
            values += [('events_decoded', str(c.events)), ('lost_packets', str(c.lost_packets)),
                       ('bad_messages', str(c.bad_messages)),
                       ('unknown_encoding', str(c.unknown_encoding)),
                       ('events_outside_sensor', str(c.outside_sensor))]
        values += [('time_resets', str(self._cutter.time_resets)),
                   ('time_jumps', str(self._cutter.time_jumps))]
        if self._latencies_ms:
            values.append(('latency_ms_median', f'{np.median(self._latencies_ms):.0f}'))
        if self._process_ms:
            values.append(('process_ms_median', f'{np.median(self._process_ms):.1f}'))
        ready = False
        if session is not None:
            st = session.stats
            cov = session.coverage()
            ready = cov.ready
            values += [('windows_processed', str(st.windows_processed)),
                       ('windows_accepted', str(st.windows_accepted)),
                       ('views_kept', str(cov.views))]
            for reason, count in sorted(st.rejections.items()):
                values.append((f'rejected.{reason}', str(count)))
            for name, value in cov.as_dict().items():
                values.append((f'coverage.{name}', f'{value:.2f}'))
            values.append(('calibration_ready', str(ready).lower()))
            if cov.missing:
                values.append(('missing', cov.missing))
            status.message = ('ready to calibrate: call ~/calibrate' if ready else
                              f'collecting views ({cov.views} kept): {cov.missing}')
        else:
            status.message = 'waiting for events'
        problems = counters['windows_dropped'] or counters['worker_errors'] or (
            dec is not None and (dec.counters.bad_messages or dec.counters.lost_packets))
        status.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        status.values = [KeyValue(key=k, value=v) for k, v in values]
        msg.status = [status]
        self._pub_status.publish(msg)

    # ------------------------------------------------------------------ services

    def _output_path(self) -> Path:
        if self.config.output_path:
            return Path(os.path.expanduser(self.config.output_path))
        ros_home = os.environ.get('ROS_HOME') or os.path.join(os.path.expanduser('~'), '.ros')
        return Path(ros_home) / 'camera_info' / f'{self.config.camera_name}.yaml'

    def _on_calibrate(self, request, response):
        session = self._session
        if session is None:
            response.success = False
            response.message = 'no events received yet'
            return response
        try:
            result = session.calibrate()
            info = CameraInfo.from_camera(result.camera, self.config.camera_name)
            path = write_camera_info(self._output_path(), info)
        except (CalibrationError, CameraInfoError, OSError) as err:
            response.success = False
            response.message = str(err)
            self.get_logger().warn(f'calibration refused: {err}')
            return response
        stamp = self.get_clock().now().to_msg()
        self._pub_info.publish(camera_info_message(info, stamp, self.config.camera_name))
        cam = result.camera
        summary = (f'RMS {result.rms_px:.3f} px over {len(result.views_used)} views; '
                   f'fx {cam.fx:.2f} fy {cam.fy:.2f} cx {cam.cx:.2f} cy {cam.cy:.2f}; '
                   f'written to {path}')
        if self._set_info_client is not None:
            summary += '; ' + self._send_camera_info(info)
        self.get_logger().info('calibrated: ' + summary)
        response.success = True
        response.message = summary
        return response

    def _send_camera_info(self, info: CameraInfo) -> str:
        from sensor_msgs.srv import SetCameraInfo
        client = self._set_info_client
        name = self.config.set_camera_info_service
        if not client.wait_for_service(timeout_sec=1.0):
            return f'{name} not available'
        req = SetCameraInfo.Request()
        req.camera_info = camera_info_message(info, self.get_clock().now().to_msg(),
                                              self.config.camera_name)
        future = client.call_async(req)
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        if not done.wait(5.0):
            return f'{name} did not answer'
        res = future.result()
        return f'{name}: ' + ('accepted' if res.success else f'refused ({res.status_message})')

    def _on_reset(self, request, response):
        if self._session is not None:
            self._session.reset()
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
        if self._session is not None:
            self._session.reconfigure(config)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ misc

    def _warn(self, key: str, text: str, period_s: float = 5.0) -> None:
        now = time.monotonic()
        if now - self._last_warning.get(key, -1e9) >= period_s:
            self._last_warning[key] = now
            self.get_logger().warn(text)

    def stop_worker(self, timeout_s: float = 1.5) -> None:
        self._stop.set()
        self._wake.set()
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
    executor = MultiThreadedExecutor(num_threads=2)
    spinner = None
    try:
        node = Ibec3Node()
        executor.add_node(node)
        spinner = threading.Thread(target=executor.spin, name='ibec3_executor', daemon=True)
        spinner.start()
        while not stop.wait(0.2) and spinner.is_alive():
            pass
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.stop_worker()
        executor.shutdown(timeout_sec=1.0)
        if spinner is not None:
            spinner.join(1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
