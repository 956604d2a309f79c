"""``ibec3_node``: live calibration of an event camera while a person waves a checkerboard.

ROS glue around :class:`~ibec3_ros.live.LiveFeeder`, which does the work: the raw
subscription hands it serialized messages, its worker threads decode, window and
process them, and the node publishes what they produce (``~/iwe``, ``~/detections``),
reports ``~/status`` and serves ``~/calibrate`` and ``~/reset``. Every name is relative,
so namespaces and remapping work as usual.

With ``event_topics`` (two or more), the node calibrates a rig: one feeder per camera
on one window grid (:class:`~ibec3_ros.live_rig.LiveRig`), each camera's images on
``~/<name>/iwe`` and ``~/<name>/detections``, its result on ``~/<name>/camera_info``,
one ``/diagnostics`` status per camera and one for the rig; ``~/calibrate`` writes every
camera's YAML (the first pair's with its rectification, as camera_calibration's stereo
mode), camchain.yaml and rig.yaml, and sends each camera's result to its SetCameraInfo
service.
With ``image_topics``, frame cameras (sensor_msgs/Image) join the rig after the event
cameras: each finds the board on its frames in a worker thread of its own
(:class:`~ibec3_ros.live_rig.LiveFrameCamera`) and shows them on ``~/<name>/detections``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import signal
import sys
import threading
import time

import cv2
import numpy as np
import rclpy
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.exceptions import ParameterException, ParameterUninitializedException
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

from .config import PARAMETERS, Ibec3Config, kalibr_target, load_defaults
from .runtime import keep_freed_memory
from .core.camera_info import resolve_url
from .draw import draw_corners, draw_window
from .core.iwe import normalize_to_uint8
from .errors import CameraInfoError, ConfigError
from .io.bag import image_frame
from .io.cdr import DVS_EVENT_ARRAY, EVENT_PACKET
from .live import LiveFeeder
from .live_rig import LiveRig
from .offline_rig import camera_names
from .ros_messages import camera_info_message, image_message, message_class
from .workers import WindowWorkers, worker_count

__all__ = ['Ibec3Node', 'main']

# The event subscription's depth: drivers send up to 1000 packets a second.
_EVENT_QOS_DEPTH = 1000
# How long ~/calibrate waits for the driver's SetCameraInfo answer.
_SET_CAMERA_INFO_TIMEOUT_S = 2.0
# Frame cameras: sensor data (best effort matches every publisher), a few frames deep.
_IMAGE_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT,
                        history=HistoryPolicy.KEEP_LAST)


@dataclass(eq=False)
class _Camera:
    """One camera of the node (an event stream, or a rig's frame camera): where it comes
    from, where its results go, and its feeder once a publisher's type is known."""

    index: int
    topic: str
    name: str
    output: Path
    frame_id: str
    prefix: str                      # of its topics: '~/' alone, '~/<name>/' in a rig
    set_info_service: str
    images: bool = False             # a frame camera (sensor_msgs/Image)
    feeder: LiveFeeder | None = None
    subscription: object = None
    resolve_timer: object = None
    pub_iwe: object = None
    pub_det: object = None
    pub_info: object = None
    set_info_client: object = None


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
        # A Kalibr target file gives the board's defaults; board parameters given win.
        self._declare('target_file', defaults['target_file'])
        target = self.get_parameter('target_file').value
        if target:
            defaults = {**defaults, **kalibr_target(target)}
        for name in PARAMETERS:
            if name != 'target_file':
                self._declare(name, defaults[name])
        values = {name: self._start_value(name) for name in PARAMETERS}
        self.config = Ibec3Config(**values)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._stop = threading.Event()
        self._workers: list[threading.Thread] = []
        self._last_warning: dict[str, float] = {}
        cfg = self.config
        if cfg.rig_event_topics:
            n_events = len(cfg.rig_event_topics)
            topics = list(cfg.rig_event_topics) + list(cfg.image_topics)
            names = camera_names(topics, list(cfg.camera_names) or None)
            services = cfg.set_camera_info_services or ('',) * len(names)
            self.cameras = [_Camera(k, topic, name, resolve_url(cfg.camera_info_url, name),
                                    name, f'~/{name}/', service, images=k >= n_events)
                            for k, (topic, name, service) in
                            enumerate(zip(topics, names, services))]
            if len({c.output for c in self.cameras}) < len(self.cameras):
                raise ConfigError(f'camera_info_url {cfg.camera_info_url!r} is one file for '
                                  'every camera of the rig: put ${NAME} in it')
            self.rig: LiveRig | None = LiveRig(
                cfg, names, [self.resolve_topic_name(t) for t in topics],
                frame_cameras=len(cfg.image_topics), ros_clock=self._ros_time_ns)
        else:
            self.cameras = [_Camera(0, cfg.event_topic, cfg.camera_name,
                                    resolve_url(cfg.camera_info_url, cfg.camera_name),
                                    cfg.frame_id, '~/', cfg.set_camera_info_service)]
            self.rig = None
        # The windows' pipeline in processes of its own (see ibec3_ros.workers).
        processes = worker_count(cfg.worker_processes,
                                 sum(not camera.images for camera in self.cameras),
                                 len(self.cameras))
        self._window_workers = WindowWorkers(
            processes, on_ready=lambda pids: self.get_logger().info(
                f'{len(pids)} window worker process{"es" * (len(pids) > 1)} started '
                f'(PID {", ".join(map(str, pids))})')) if processes else None

        # Reliable, shallow: rqt_image_view (reliable) and best-effort viewers both match.
        qos_img = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE,
                             history=HistoryPolicy.KEEP_LAST)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        for camera in self.cameras:
            if not camera.images:
                camera.pub_iwe = self.create_publisher(Image, camera.prefix + 'iwe', qos_img)
            camera.pub_det = self.create_publisher(Image, camera.prefix + 'detections', qos_img)
            camera.pub_info = self.create_publisher(CameraInfoMsg, camera.prefix + 'camera_info',
                                                    latched)
        self._pub_status = self.create_publisher(DiagnosticArray, '~/status', 10)
        # Where rqt's Runtime Monitor and the diagnostic aggregators look.
        self._pub_diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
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
        for camera in self.cameras:
            if camera.set_info_service:
                from sensor_msgs.srv import SetCameraInfo
                camera.set_info_client = self.create_client(
                    SetCameraInfo, camera.set_info_service,
                    callback_group=ReentrantCallbackGroup())
        self.create_timer(cfg.status_period_s, self._publish_status)
        for camera in self.cameras:
            if camera.images:
                self._subscribe_images(camera)
            else:
                self._setup_subscription(camera)
        topics = ', '.join(f'{self.resolve_topic_name(c.topic)}' + (
            f' ({c.name})' if self.rig else '') for c in self.cameras if not c.images)
        frames = ', '.join(f'{self.resolve_topic_name(c.topic)} ({c.name})'
                           for c in self.cameras if c.images)
        self.get_logger().info(
            f'waiting for events on {topics} ({cfg.event_type})'
            + (f' and frames on {frames}' if frames else '') + f'; {cfg.board_description}')

    def _declare(self, name: str, default) -> None:
        # An empty string array is declared by its type (rclpy takes [] for bytes).
        value = default if default != () else RosParameter.Type.STRING_ARRAY
        try:
            self.declare_parameter(name, value, _descriptor(name))
        except ParameterException as err:   # a wrong type or range given at start-up
            spec = PARAMETERS[name]
            raise ConfigError(f'{name} must be {spec.type_name} ({err})') from None

    def _start_value(self, name: str):
        try:
            return self.get_parameter(name).value
        except ParameterUninitializedException:    # a string array declared by its type
            return ()

    @property
    def feeder(self) -> LiveFeeder | None:
        """The first (or only) camera's feeder; None before its first publisher."""
        return self.cameras[0].feeder

    def _ros_time_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    # ------------------------------------------------------------------ subscription

    def _setup_subscription(self, camera: _Camera) -> None:
        wanted = self.config.event_type
        if wanted != 'auto' and self.config.event_qos != 'auto':
            self._subscribe(wanted, self.config.event_qos == 'reliable', camera)
            return
        camera.resolve_timer = self.create_timer(0.5, lambda: self._resolve_publisher(camera))
        self._resolve_publisher(camera)

    def _resolve_publisher(self, camera: _Camera) -> None:
        """Subscribe once a publisher appears: its type (``auto``) and its reliability.

        Like ROS's camera_calibration, the QoS follows the publishers: best effort (which
        matches everyone) unless every publisher is reliable, so that a reliable source
        such as a bag replay loses nothing.
        """
        if camera.subscription is not None:
            return
        topic = self.resolve_topic_name(camera.topic)
        infos = self.get_publishers_info_by_topic(topic)
        types = {info.topic_type for info in infos}
        wanted = self.config.event_type
        supported = [t for t in (DVS_EVENT_ARRAY, EVENT_PACKET)
                     if t in types and wanted in ('auto', t)]
        if not supported:
            if types:
                self._warn(f'type{camera.index}', f'{topic} has type {sorted(types)}; expected '
                           f'{wanted if wanted != "auto" else [DVS_EVENT_ARRAY, EVENT_PACKET]}')
            return
        if self.config.event_qos == 'auto':
            reliable = all(info.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                           for info in infos if info.topic_type == supported[0])
        else:
            reliable = self.config.event_qos == 'reliable'
        if self._subscribe(supported[0], reliable, camera) and camera.resolve_timer is not None:
            camera.resolve_timer.cancel()

    def _subscribe(self, type_name: str, reliable: bool, camera: _Camera | None = None) -> bool:
        camera = camera or self.cameras[0]
        try:
            cls = message_class(type_name)
        except ImportError:
            self._warn('import', f'{type_name} is not installed (see README: interface '
                       'packages); cannot subscribe')
            return False
        qos = QoSProfile(depth=_EVENT_QOS_DEPTH, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE if reliable else
                         ReliabilityPolicy.BEST_EFFORT)
        if self.rig is not None:
            feeder = self.rig.start(camera.index, type_name, self._window_workers)
        else:
            feeder = LiveFeeder(self.config, type_name, ros_clock=self._ros_time_ns,
                                workers=self._window_workers)
        camera.feeder = feeder

        def on_result(result, window, camera=camera):
            self._publish_result(camera, result, window)
        workers = [threading.Thread(target=feeder.work,
                                    name=f'ibec3_worker{camera.index}_{k}',
                                    args=(self._stop, on_result, self._on_worker_error),
                                    daemon=True)
                   for k in range(self.config.worker_threads)]
        for worker in workers:
            worker.start()
        self._workers += workers
        camera.subscription = self.create_subscription(cls, camera.topic, feeder.push, qos,
                                                       raw=True)
        self.get_logger().info(f'subscribed to {camera.subscription.topic_name} as {type_name} '
                               f'({"reliable" if reliable else "best effort"})')
        return True

    def _subscribe_images(self, camera: _Camera) -> None:
        """A frame camera's subscription (frames pushed to its LiveFrameCamera at once)
        and its worker thread (the board found on each, shown on ``detections``)."""
        frames = self.rig.frames[camera.index - len(self.rig.feeders)]

        def on_image(msg: Image) -> None:
            stamp_ns, grey = image_frame(msg)
            if grey is None:
                self._warn(f'image{camera.index}', f'{camera.subscription.topic_name}: frames '
                           f'of encoding {msg.encoding!r} cannot be read (mono8/16, rgb8, '
                           'bgr8 and their alpha kinds can); counted as refused')
            frames.push(stamp_ns, grey)

        def on_frame(stamp_ns, image, corners):
            self._publish_frame(camera, stamp_ns, image, corners)
        worker = threading.Thread(target=frames.work, name=f'ibec3_frames{camera.index}',
                                  args=(self._stop, on_frame, self._on_worker_error),
                                  daemon=True)
        worker.start()
        self._workers.append(worker)
        camera.subscription = self.create_subscription(Image, camera.topic, on_image, _IMAGE_QOS)
        self.get_logger().info(f'subscribed to {camera.subscription.topic_name} as '
                               'sensor_msgs/msg/Image (a frame camera)')

    # ------------------------------------------------------------------ outputs

    def _publish_frame(self, camera: _Camera, stamp_ns: int, image: np.ndarray,
                       corners: np.ndarray | None) -> None:
        """A frame camera's frame on ``detections``, its board's corners drawn as
        camera_calibration draws them."""
        if not (self.config.publish_detections and camera.pub_det.get_subscription_count()):
            return
        shown = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        if corners is not None:
            draw_corners(shown, corners, *self.config.corner_grid)
        stamp = rclpy.time.Time(nanoseconds=int(stamp_ns)).to_msg()
        camera.pub_det.publish(image_message(shown, 'bgr8', stamp, camera.frame_id))

    def _publish_result(self, camera: _Camera, result, window) -> None:
        if self.rig is not None:
            self.rig.on_result(camera.index, result)
        feeder = camera.feeder
        stamp = rclpy.time.Time(nanoseconds=feeder.ros_time_ns(window.t_ref_ns)).to_msg()
        frame = camera.frame_id
        if result.accepted and result.iwe is not None:
            camera.pub_iwe.publish(image_message(normalize_to_uint8(result.iwe), 'mono8',
                                                 stamp, frame))
        if self.config.publish_detections and camera.pub_det.get_subscription_count() > 0:
            det = result.detection
            session = feeder.session
            events = window.events
            image = draw_window(result.iwe, shape=(events.height, events.width),
                                corners=None if det is None else det.corners,
                                cols=self.config.corner_grid[0], rows=self.config.corner_grid[1],
                                velocity_px_s=None if result.motion is None else
                                result.motion.velocity_px_s, window_s=self.config.window_s,
                                reason=result.reason,
                                coverage=session.coverage() if session else None)
            camera.pub_det.publish(image_message(image, 'bgr8', stamp, frame))

    def _on_worker_error(self, err: Exception) -> None:
        self._warn('worker', f'worker error (counted, continuing): {err!r}')

    def _publish_status(self) -> None:
        """~/status and /diagnostics, as diagnostic_updater publishes: name, hardware id,
        level, message and values; a rig: one status per camera, then the rig's."""
        node_name = self.get_fully_qualified_name().lstrip('/')
        reports = ([c.feeder.status() if c.feeder else None for c in self.cameras]
                   if self.rig is None else self.rig.status())
        msg = DiagnosticArray()
        for k, report in enumerate(reports):
            status = DiagnosticStatus()
            status.name = f'{node_name}: event camera calibration'
            if k < len(self.cameras):
                camera = self.cameras[k]
                status.hardware_id = camera.name
                if self.rig is not None:
                    status.name += f' ({camera.name})'
            else:
                status.name += ' (rig)'
                status.hardware_id = ' '.join(c.name for c in self.cameras)
            if report is None:
                status.level = DiagnosticStatus.OK
                status.message = 'waiting for events'
                status.values = [KeyValue(key='event_type', value='waiting for a publisher')]
            else:
                status.level = bytes([report.level])
                status.message = report.message
                status.values = [KeyValue(key=k, value=v) for k, v in report.values]
            msg.status.append(status)
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.cameras[0].frame_id
        self._pub_status.publish(msg)
        self._pub_diagnostics.publish(msg)

    # ------------------------------------------------------------------ services

    async def _on_calibrate(self, request, response):
        """Calibrate in a thread of its own: the executor (one thread, which the event
        subscription needs every millisecond) goes on meanwhile."""
        if self.feeder is None and self.rig is None:
            response.success, response.message = False, 'no events received yet'
            return response
        if self._calibrating:   # one call at a time, until the driver has answered too
            response.success = False
            response.message = 'a calibration is already running; try again when it has answered'
            return response
        self._calibrating = True
        try:
            if self.rig is None:
                camera = self.cameras[0]
                outcome = await self._in_thread(self.feeder.calibrate, camera.output,
                                                camera.name)
                infos = [outcome.info]
            else:
                outcome = await self._in_thread(self.rig.calibrate,
                                                [c.output for c in self.cameras])
                infos = outcome.infos
            response.success, response.message = outcome.success, outcome.message
            if not outcome.success:
                self.get_logger().warn(f'calibration refused: {outcome.message}')
                return response
            stamp = self.get_clock().now().to_msg()
            for camera, info in zip(self.cameras, infos):
                camera.pub_info.publish(camera_info_message(info, stamp, camera.frame_id))
                if camera.set_info_client is not None:
                    response.message += '; ' + await self._in_thread(self._send_camera_info,
                                                                     camera, info)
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

    def _send_camera_info(self, camera: _Camera, info) -> str:
        """Send a camera's result to its driver; wait a little for the answer (never for
        long).

        Runs in a thread of its own (:meth:`_in_thread`): the answer arrives through the
        executor, which is free meanwhile.
        """
        from sensor_msgs.srv import SetCameraInfo
        client = camera.set_info_client
        name = camera.set_info_service
        if not client.service_is_ready():
            return f'{name} not available'
        req = SetCameraInfo.Request()
        req.camera_info = camera_info_message(info, self.get_clock().now().to_msg(),
                                              camera.frame_id)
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
        """Write calibrationdata.tar.gz beside the YAML (as camera_calibration's SAVE); a
        rig: calibrationdata_<name>.tar.gz per camera."""
        if self.feeder is None and self.rig is None:
            response.success, response.message = False, 'no events received yet'
            return response
        if self.rig is None:
            camera = self.cameras[0]
            outcome = await self._in_thread(self.feeder.save, camera.output, camera.name)
        else:
            outcome = await self._in_thread(self.rig.save, [c.output for c in self.cameras])
        response.success, response.message = outcome.success, outcome.message
        (self.get_logger().info if outcome.success else self.get_logger().warn)(
            'save: ' + outcome.message)
        return response

    def _on_reset(self, request, response):
        if self.rig is not None:
            self.rig.reset()
        elif self.feeder is not None:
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
            value = tuple(p.value or ()) if spec.kind is tuple else p.value
            if not spec.runtime and value != getattr(self.config, p.name):
                return SetParametersResult(successful=False,
                                           reason=f'{p.name} takes effect at start-up only')
            changes[p.name] = value
        try:
            config = self.config.updated(**changes)
        except ConfigError as err:
            return SetParametersResult(successful=False, reason=str(err))
        self.config = config
        if self.rig is not None:
            self.rig.reconfigure(config)
        elif self.feeder is not None:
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
        for camera in self.cameras:
            if camera.feeder is not None:
                camera.feeder.wake()
        for frames in self.rig.frames if self.rig is not None else ():
            frames.wake()
        deadline = time.monotonic() + timeout_s
        for worker in self._workers:
            worker.join(max(0.0, deadline - time.monotonic()))
        if self._window_workers is not None:
            self._window_workers.close()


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
