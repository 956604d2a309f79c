"""Parameters of ibec3_ros: one schema, defaults from ``config/ibec3.yaml``.

The YAML file (ROS 2 params-file form) holds every default; this module holds what a
YAML file cannot: each parameter's type, description, allowed range and whether it may
change while the node runs, declared once as a field of :class:`Ibec3Config`
(:data:`PARAMETERS` is made from them). The node declares its ROS parameters from
:data:`PARAMETERS`; the command line builds an :class:`Ibec3Config` from the same file
and its flags. Neither repeats a default.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from functools import lru_cache
from pathlib import Path
import re
from typing import TYPE_CHECKING, Any

import yaml

from .errors import ConfigError
from .resources import config_path

if TYPE_CHECKING:
    import numpy as np

    from .core.markers import AprilGridSpec, CharucoSpec

__all__ = ['Parameter', 'PARAMETERS', 'Ibec3Config', 'load_config', 'load_defaults',
           'MAX_SENSOR_SIDE', 'camera_names_problem', 'check_sensor_size', 'valid_camera_name',
           'kalibr_target']

# The largest sensors made today are 1280 x 960; 4096 leaves room and keeps one IWE of
# the sensor below 128 MB (a claim of 65535 x 65535 would ask for 32 GiB).
MAX_SENSOR_SIDE = 4096


def valid_camera_name(name: str) -> bool:
    """camera_info_manager's rule for camera names: letters, digits and '_' only."""
    return re.fullmatch(r'[A-Za-z0-9_]+', name) is not None


def camera_names_problem(names, count: int) -> str | None:
    """What is wrong with a rig's camera names for ``count`` cameras (none given: each
    topic's namespace), or None: one per camera, each different, camera_info_manager's
    characters only."""
    if names and len(names) != count:
        return f'one name per camera ({count})'
    if any(not valid_camera_name(n) for n in names) or len(set(names)) < len(names):
        return 'each one different, of letters, digits and _ only (camera_info_manager)'
    return None


def check_sensor_size(width: int, height: int) -> None:
    """Raise ConfigError unless a configured sensor size is usable (0 x 0: from messages)."""
    if (width > 0) != (height > 0):
        raise ConfigError(f'sensor size {width}x{height}: set both sensor_width and '
                          'sensor_height, or neither (0 takes them from the messages)')
    if not (0 <= width <= MAX_SENSOR_SIDE and 0 <= height <= MAX_SENSOR_SIDE):
        raise ConfigError(f'sensor size {width}x{height}: each side must be at most '
                          f'{MAX_SENSOR_SIDE} pixels')


@dataclass(frozen=True)
class Parameter:
    """Schema of one parameter.

    Attributes
    ----------
    name : str
    kind : type
        bool, int, float, str, or tuple (of strings: a ROS string array; an empty one is
        left out of the defaults file, where ROS's YAML parser cannot type it).
    description : str
    low, high : float or None
        Inclusive numeric range.
    choices : tuple of str, optional
        Allowed values of a string parameter.
    runtime : bool
        May be changed while the node runs (thresholds); others need a restart.
    """

    name: str
    kind: type
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    runtime: bool = False

    @property
    def type_name(self) -> str:
        return 'a list of strings' if self.kind is tuple else self.kind.__name__

    def check(self, value: Any) -> Any:
        """Return ``value`` converted to this parameter's type, or raise ConfigError."""
        try:
            if self.kind is bool:
                if not isinstance(value, bool):
                    raise TypeError
                converted: Any = value
            elif self.kind is int:
                if isinstance(value, bool) or float(value) != int(value):
                    raise TypeError
                converted = int(value)
            elif self.kind is float:
                if isinstance(value, bool):
                    raise TypeError
                converted = float(value)
            elif self.kind is tuple:
                if value is None:           # a ROS string array declared without a value
                    value = ()
                if isinstance(value, str) or not all(isinstance(v, str) for v in value):
                    raise TypeError
                converted = tuple(value)
            else:
                converted = str(value)
        except (TypeError, ValueError):
            raise ConfigError(f'{self.name} must be {self.type_name}, got {value!r}') from None
        if self.low is not None and converted < self.low:
            raise ConfigError(f'{self.name} = {converted} is below its minimum {self.low}')
        if self.high is not None and converted > self.high:
            raise ConfigError(f'{self.name} = {converted} is above its maximum {self.high}')
        if self.choices and converted not in self.choices:
            raise ConfigError(f'{self.name} = {converted!r}; choose one of {list(self.choices)}')
        return converted


def _read_params_file(path: Path) -> dict[str, Any]:
    """Parameters of the ibec3 node (keys /**, /**/ibec3, ibec3, /ibec3) from a ROS 2 params
    file."""
    try:
        doc = yaml.safe_load(path.read_text(encoding='utf-8'))
    except (OSError, yaml.YAMLError) as err:
        raise ConfigError(f'cannot read parameters from {path}: {err}') from err
    if not isinstance(doc, dict):
        raise ConfigError(f'{path} is not a ROS 2 params file (a mapping)')
    merged: dict[str, Any] = {}
    for node_name in ('/**', '/**/ibec3', 'ibec3', '/ibec3'):
        section = doc.get(node_name)
        if isinstance(section, dict) and isinstance(section.get('ros__parameters'), dict):
            merged.update(section['ros__parameters'])
    if not merged and 'ros__parameters' not in str(doc):
        merged = {k: v for k, v in doc.items() if not isinstance(v, dict)}
    return merged


@lru_cache(maxsize=1)
def _defaults() -> dict[str, Any]:
    values = _read_params_file(config_path())
    values = {**{name: () for name, spec in PARAMETERS.items() if spec.kind is tuple}, **values}
    missing = sorted(set(PARAMETERS) - set(values))
    if missing:
        raise ConfigError(f'{config_path()} lacks defaults for {missing}')
    return {name: PARAMETERS[name].check(values[name]) for name in PARAMETERS}


def load_defaults() -> dict[str, Any]:
    """Defaults of every parameter, from the installed ``config/ibec3.yaml`` (read once)."""
    return dict(_defaults())


def _param(description: str, low: float | None = None, high: float | None = None, *,
           choices: tuple[str, ...] = (), runtime: bool = False):
    """A field of :class:`Ibec3Config` with its schema (see :class:`Parameter`)."""
    return field(metadata={'schema': dict(description=description, low=low, high=high,
                                          choices=choices, runtime=runtime)})


@dataclass(frozen=True, init=False)
class Ibec3Config:
    """Every parameter of ibec3_ros, validated: each declared here once, with its type,
    description, range and whether it may change at run time (:data:`PARAMETERS`).

    ``Ibec3Config(**values)`` takes any parameters by name; the rest are the defaults of
    ``config/ibec3.yaml``, which is read the first time a configuration is made (not at
    import).
    """

    event_topic: str = _param('Event stream topic (relative names follow the namespace).')
    event_type: str = _param(
        'Message type of event_topic; auto picks it from the publisher.',
        choices=('auto', 'dvs_msgs/msg/EventArray', 'event_camera_msgs/msg/EventPacket'))
    event_qos: str = _param(
        'Reliability of the event subscription; auto is best effort unless every publisher is '
        'reliable.', choices=('auto', 'best_effort', 'reliable'))
    sensor_width: int = _param(
        'Sensor width in pixels; 0 takes it from the messages.', 0, MAX_SENSOR_SIDE)
    sensor_height: int = _param(
        'Sensor height in pixels; 0 takes it from the messages.', 0, MAX_SENSOR_SIDE)
    buffer_max_events: int = _param('Events buffered before the oldest are dropped.', 1e5, 5e8)
    buffer_max_s: float = _param(
        'Seconds of events buffered before the oldest are dropped.', 0.2, 60.0)
    max_pending_windows: int = _param(
        'Windows (a rig\'s frame camera: frames) waiting for the worker before the oldest are '
        'dropped.', 1, 1000)
    worker_threads: int = _param('Threads processing windows in parallel.', 1, 16)
    worker_processes: int = _param(
        'Processes running the windows\' pipeline, shared by the event cameras (node only): 0 '
        'runs it in the node\'s own process; -1 one per event camera of a rig (at most the '
        'cores), none for one camera alone.',
        -1, 16)
    camera_name: str = _param(
        'Camera name written into the camera_info file (letters, digits, _: as '
        'camera_info_manager).')
    camera_info_url: str = _param(
        'Where to write the camera_info YAML, as camera_info_manager reads it: file:// or '
        'package://, with ${NAME} and ${ROS_HOME}.')
    frame_id: str = _param('frame_id of every published message.')
    set_camera_info_service: str = _param(
        "Also send the result to this sensor_msgs/srv/SetCameraInfo service ('' = do not).")
    status_period_s: float = _param('Period of ~/status, seconds.', 0.05, 60.0)
    publish_detections: bool = _param(
        'Publish ~/detections for every processed window.', runtime=True)
    board_cols: int = _param('Inner corners per board row (an AprilGrid: tags per row, '
                             "Kalibr's tagCols).", 2, 100)
    board_rows: int = _param('Inner corners per board column (an AprilGrid: tags per '
                             "column, Kalibr's tagRows).", 2, 100)
    square_size_m: float = _param("Side of one board square (an AprilGrid: of one tag, "
                                  "Kalibr's tagSize), metres.", 0.0001, 10.0)
    board_type: str = _param(
        'checkerboard, charuco (OpenCV\'s ChArUco layout: (board_cols + 1) x '
        '(board_rows + 1) squares, camera_calibration\'s --size; markers read from the '
        'events, partial views placed by them) or aprilgrid (Kalibr\'s: board_cols x '
        'board_rows tags of the 36h11 family, their corners the board\'s).',
        choices=('checkerboard', 'charuco', 'aprilgrid'))
    tag_spacing: float = _param(
        "AprilGrid: gap between tags in tag sizes (Kalibr's tagSpacing).", 0.01, 1.0)
    target_file: str = _param(
        "A Kalibr target YAML (aprilgrid or checkerboard): the board's defaults (board_type, "
        "board_cols, board_rows, square_size_m, tag_spacing); any of them given as well wins "
        "('' = none).")
    marker_size_m: float = _param('ChArUco: side of one marker, metres.', 0.0001, 10.0)
    charuco_legacy: bool = _param(
        "ChArUco: OpenCV's layout before 4.6 (calib.io's boards): with an even number of "
        'rows of squares, a white square at the top left.')
    aruco_dictionary: str = _param(
        "ChArUco: the markers' ArUco dictionary, as camera_calibration's --aruco_dict "
        "(4x4_50, 5x5_100, ...; OpenCV's DICT_ names too).")
    target_motion: str = _param(
        'How the board shows itself: moving (waved), flashing (a still board flashing on a '
        'screen), or auto (decided per window: a window with a periodic event rate that the '
        'motion stages find still or reject takes the flashing stages).',
        choices=('auto', 'moving', 'flashing'), runtime=True)
    flicker_filter: str = _param(
        'auto: find the events of a lamp flickering at 100 or 120 Hz in each window (pixels '
        'firing at one phase of every period) and remove them; off: keep every event.',
        choices=('auto', 'off'), runtime=True)
    flash_min_contrast: float = _param(
        "Flashing: smallest (toggling - still) / toggling ratio of the squares' event counts.",
        0.0, 1.0, runtime=True)
    flash_refine_corners: bool = _param(
        "Flashing: refine the corners by point symmetry (opposite squares of a corner fire "
        "alike); false keeps OpenCV's findChessboardCornersSB corners.", runtime=True)
    burst_retry_gap_s: float = _param(
        'A moving window whose lattice or sharpness checks fail is tried once more on the first '
        "event of each pixel's bursts (events of one pixel and polarity this close after the "
        "previous are left out, or closer than 3x the window's median spacing of such events "
        'where that is longer); 0: no retry.', 0.0, 0.1, runtime=True)
    scale_to_sensor: bool = _param(
        'min_events, min_speed_px_s and max_speed_px_s are for a 346x260 sensor (a DAVIS346) and '
        'scale with the sensor: event counts with its area, speeds with its width.', runtime=True)
    window_s: float = _param('Duration of one event window, seconds.', 0.005, 2.0)
    window_overlap: float = _param('Fraction of a window shared with the next.', 0.0, 0.95)
    min_events: int = _param('Fewest events in a usable window.', 10, 1e8, runtime=True)
    max_window_events: int = _param(
        'A window with more events is thinned evenly to this many before anything else (a large '
        "sensor's windows then cost what a DAVIS346's do); 0 = every event.", 0, 1e9, runtime=True)
    corner_window_fraction: float = _param(
        'Central fraction of the window whose events make the IWE corners are found on (less blur'
        ' from acceleration).', 0.1, 1.0, runtime=True)
    objective: str = _param(
        'Contrast objective of the motion fit.', choices=('r1', 'variance'), runtime=True)
    r1_epsilon: float = _param(
        "Constant of R1's second term (eq. 6).", 1e-06, 0.999999, runtime=True)
    objective_sigma_px: float = _param(
        'Gaussian smoothing of the IWE in the objective, px.', 0.0, 5.0, runtime=True)
    max_speed_px_s: float = _param(
        'Fastest image motion the fit searches, px/s.', 100.0, 1e5, runtime=True)
    max_fit_events: int = _param(
        'Events the motion optimizer uses (subsampled above).', 1000, 1e7, runtime=True)
    min_speed_px_s: float = _param(
        'Slowest usable motion, px/s (paper: 50).', 0.0, 1e5, runtime=True)
    min_motion_gain: float = _param(
        'IWE variance gain over zero motion a window needs.', 1.0, 1000.0, runtime=True)
    max_edge_width_px: float = _param(
        'Widest mean IWE line of a sharp window, px.', 1.0, 50.0, runtime=True)
    max_acceleration_shift_px: float = _param(
        'Largest shift of the corners that the acceleration within a window may cause (|a| span^2'
        ' / 24): the corner span is shortened until it would not, px; 0 = never shortened.',
        0.0, 100.0, runtime=True)
    max_axis_angle_deg: float = _param(
        'Motions closer than this to a board axis are rejected, degrees (paper: 10).',
        0.0, 45.0, runtime=True)
    corner_quality_level: float = _param(
        'Shi-Tomasi threshold relative to the strongest.', 1e-05, 0.5, runtime=True)
    tau_spacing: float = _param(
        'Largest spacing std/mean along a row or column (paper: 0.1).', 0.0, 1.0, runtime=True)
    tau_orthogonality: float = _param(
        'Largest mean |cos| of row and column directions (paper: 0.2).', 0.0, 1.0, runtime=True)
    max_snap_fraction: float = _param(
        'Largest snap distance, fraction of the spacing.', 0.05, 0.5, runtime=True)
    max_homography_residual: float = _param(
        "Largest distance of a corner from the grid's homography bent by one radial term, "
        'fraction of the spacing.', 0.0, 1.0, runtime=True)
    partial_boards: bool = _param(
        'Where the whole board is not in view, keep its largest block of corners (at least '
        '3 a side, a quarter of the board) as a partial view; not used for rigs.',
        runtime=True)
    coverage_min_distance: float = _param(
        'L1 coverage distance a new view needs (ROS: 0.2).', 0.0, 4.0, runtime=True)
    min_views: int = _param('Fewest views to calibrate from.', 4, 10000, runtime=True)
    require_full_coverage: bool = _param(
        'Calibrate only with full coverage bars (or ready_views views), as camera_calibration '
        'does; else from min_views views on.', runtime=True)
    ready_views: int = _param(
        'Views after which calibration runs whatever the coverage (ROS: 40, at its coverage '
        'distance of 0.2).',
        4, 10000, runtime=True)
    max_views: int = _param('Most views kept.', 4, 10000, runtime=True)
    distortion_model: str = _param(
        'Lens model to calibrate.',
        choices=('plumb_bob', 'rational_polynomial', 'equidistant'), runtime=True)
    fix_k3: bool = _param('Hold k3 at zero (plumb_bob, rational_polynomial).', runtime=True)
    outlier_mads: float = _param(
        'Views whose RMS exceeds the median by this many robust standard deviations are dropped.',
        1.0, 100.0, runtime=True)
    refine_passes: int = _param(
        "Passes that re-locate every view's corners on an IWE compensated by planar flow in "
        "undistorted coordinates, then calibrate again (0 = the paper's single-velocity corners "
        'only).', 0, 5, runtime=True)
    estimate_time_offset: bool = _param(
        "Rigs: fit every camera's clock offset to the first camera's (off: the clocks are "
        'one).', runtime=True)
    event_topics: tuple = _param(
        'Rigs (node): one event topic per camera, the first the reference of the rig; '
        'replaces event_topic. Empty: one camera, on event_topic.')
    image_topics: tuple = _param(
        'Rigs (node): frame cameras, a sensor_msgs/msg/Image topic each, after the event '
        'cameras (event_topics, or event_topic alone). Empty: none.')
    camera_names: tuple = _param(
        "Rigs (node): a camera name per camera, event_topics' then image_topics' (default: "
        "each topic's namespace, /left/events -> left).")
    set_camera_info_services: tuple = _param(
        'Rigs (node): a sensor_msgs/srv/SetCameraInfo service per camera (as camera_names) '
        "to send its result to ('' = not that camera). Empty: none.")

    def __init__(self, **values: Any) -> None:
        unknown = sorted(set(values) - set(PARAMETERS))
        if unknown:
            raise ConfigError(f'unknown parameters {unknown}')
        merged = {**_defaults(), **values}
        for name, spec in PARAMETERS.items():
            object.__setattr__(self, name, spec.check(merged[name]))
        if self.ready_views < self.min_views:
            raise ConfigError('ready_views must be at least min_views')
        check_sensor_size(self.sensor_width, self.sensor_height)
        if not valid_camera_name(self.camera_name):
            raise ConfigError(f'camera_name {self.camera_name!r}: camera_info_manager accepts '
                              'letters, digits and _ only')
        self._check_rig()
        if self.board_type in ('charuco', 'aprilgrid'):
            try:
                self.charuco, self.aprilgrid
            except ValueError as err:
                raise ConfigError(f'board_type {self.board_type}: {err}') from None
        elif min(self.board_cols, self.board_rows) < 3:
            raise ConfigError(f'a {self.board_cols}x{self.board_rows} board: at least 3 '
                              'inner corners a side')
        if self.camera_info_url and not self.camera_info_url.startswith(('file://',
                                                                         'package://')):
            raise ConfigError(f'camera_info_url {self.camera_info_url!r}: expected file:// or '
                              'package://')

    @property
    def charuco(self) -> 'CharucoSpec | None':
        """The ChArUco board (``board_type: charuco``), or None for a checkerboard."""
        if self.board_type != 'charuco':
            return None
        from .core.markers import CharucoSpec   # the core imports this module
        return CharucoSpec(self.board_cols, self.board_rows, self.square_size_m,
                           self.marker_size_m, self.aruco_dictionary, self.charuco_legacy)

    @property
    def aprilgrid(self) -> 'AprilGridSpec | None':
        """The AprilGrid (``board_type: aprilgrid``), or None."""
        if self.board_type != 'aprilgrid':
            return None
        from .core.markers import AprilGridSpec
        return AprilGridSpec(self.board_cols, self.board_rows, self.square_size_m,
                             self.tag_spacing)

    @property
    def board_description(self) -> str:
        """The board in words, for logs."""
        s = f'{self.square_size_m:g} m'
        if self.aprilgrid is not None:
            return (f'AprilGrid of {self.board_cols}x{self.board_rows} tags of {s}, '
                    f'spacing {self.tag_spacing:g}')
        corners = f'{self.board_cols}x{self.board_rows} inner corners, {s} squares'
        if self.charuco is not None:
            return (f'{corners} of a ChArUco board, {self.marker_size_m:g} m markers '
                    f'({self.aruco_dictionary})')
        return corners

    @property
    def marker_board(self) -> 'CharucoSpec | AprilGridSpec | None':
        """The board's markers' description (a ChArUco board or an AprilGrid), or None
        for a checkerboard."""
        return self.charuco or self.aprilgrid

    @property
    def corner_grid(self) -> tuple[int, int]:
        """(cols, rows) of the board's corners as its views hold them: the inner corners
        of squares, or an AprilGrid's tags' corners (twice its tags a side)."""
        grid = self.aprilgrid
        return (self.board_cols, self.board_rows) if grid is None else (
            grid.corner_cols, grid.corner_rows)

    @property
    def board_points(self) -> 'np.ndarray':
        """The board's corners in its own frame by ID, (K, 3) float32, metres."""
        from .core.corners import object_points
        from .core.markers import aprilgrid_points
        grid = self.aprilgrid
        if grid is not None:
            return aprilgrid_points(grid)
        return object_points(self.board_cols, self.board_rows, self.square_size_m)

    @property
    def board_lattice(self) -> 'np.ndarray | None':
        """Board coordinates of the corners, (rows, cols, 2), where they are not a regular
        grid (an AprilGrid's); None otherwise."""
        from .core.markers import aprilgrid_lattice
        grid = self.aprilgrid
        return None if grid is None else aprilgrid_lattice(grid)

    @property
    def rig_event_topics(self) -> tuple:
        """A rig's event cameras' topics: ``event_topics``, or ``event_topic`` alone
        beside ``image_topics``; empty without a rig."""
        return self.event_topics or ((self.event_topic,) if self.image_topics else ())

    def _check_rig(self) -> None:
        topics = self.rig_event_topics + self.image_topics
        if len(self.event_topics) == 1 and not self.image_topics:
            raise ConfigError(f'event_topics {list(self.event_topics)}: a rig has two cameras '
                              'or more (one camera: event_topic)')
        if len(set(topics)) < len(topics) or any(not t for t in topics):
            raise ConfigError(f'event_topics and image_topics {list(topics)}: each camera a '
                              'topic of its own')
        problem = camera_names_problem(self.camera_names, len(topics))
        if problem:
            raise ConfigError(f'camera_names {list(self.camera_names)}: {problem}')
        services = self.set_camera_info_services
        if services and len(services) != len(topics):
            raise ConfigError(f'set_camera_info_services {list(services)}: one per camera '
                              f'({len(topics)}), \'\' for none')

    def for_sensor(self, width: int, height: int) -> 'Ibec3Config':
        """The thresholds for a ``width`` x ``height`` sensor (``scale_to_sensor``): the
        event floor scales with the pixel count, the speeds with the width (a board waved
        alike in front of a larger sensor fills as much of its image, so its image
        speeds grow with the width and its events with the area)."""
        return _for_sensor(self, int(width), int(height))

    def updated(self, **changes: Any) -> 'Ibec3Config':
        """Return a copy with some parameters changed (validated)."""
        return Ibec3Config(**{**self.as_dict(), **changes})

    def as_dict(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in PARAMETERS}


# The sensor the event and speed thresholds are given for (scale_to_sensor).
REFERENCE_SENSOR = (346, 260)


@lru_cache(maxsize=64)
def _for_sensor(config: Ibec3Config, width: int, height: int) -> Ibec3Config:
    ref_w, ref_h = REFERENCE_SENSOR
    if not config.scale_to_sensor or (width, height) == REFERENCE_SENSOR or width <= 0:
        return config
    area = width * height / (ref_w * ref_h)
    linear = width / ref_w
    spec = PARAMETERS['max_speed_px_s']
    return config.updated(
        min_events=max(10, int(round(config.min_events * area))),
        min_speed_px_s=config.min_speed_px_s * linear,
        max_speed_px_s=min(max(config.max_speed_px_s * linear, spec.low), spec.high))


_KINDS = {'bool': bool, 'int': int, 'float': float, 'str': str, 'tuple': tuple}
PARAMETERS: dict[str, Parameter] = {
    f.name: Parameter(f.name, _KINDS[f.type], **f.metadata['schema'])
    for f in fields(Ibec3Config)}


def load_config(path: str | Path | None = None, **overrides: Any) -> Ibec3Config:
    """Configuration from a params file (default: the installed one), then overrides.

    Unknown keys in the file are an error, so a misspelt parameter does not silently
    keep its default.
    """
    values: dict[str, Any] = {}
    if path is not None:
        values = _read_params_file(Path(path))
        unknown = sorted(set(values) - set(PARAMETERS))
        if unknown:
            raise ConfigError(f'{path}: unknown parameters {unknown}')
    values.update({k: v for k, v in overrides.items() if v is not None})
    target = values.get('target_file')
    return Ibec3Config(**({**kalibr_target(target), **values} if target else values))


# Kalibr's target YAML keys (its wiki's "Calibration targets") to this package's board.
_KALIBR_TARGETS = {
    'aprilgrid': ({'tagCols': 'board_cols', 'tagRows': 'board_rows', 'tagSize': 'square_size_m',
                   'tagSpacing': 'tag_spacing'}, 'aprilgrid'),
    'checkerboard': ({'targetCols': 'board_cols', 'targetRows': 'board_rows',
                      'rowSpacingMeters': 'square_size_m'}, 'checkerboard'),
}


def kalibr_target(path: str | Path) -> dict[str, Any]:
    """The board parameters of a Kalibr target YAML (``target_type`` aprilgrid or
    checkerboard), as defaults under the ones given (``target_file``)."""
    try:
        target = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as err:
        raise ConfigError(f'{path}: cannot read a Kalibr target: {err}') from None
    kind = str(target.get('target_type', '')).strip() if isinstance(target, dict) else ''
    if kind not in _KALIBR_TARGETS:
        raise ConfigError(f'{path}: target_type {kind or None!r}; this package reads Kalibr\'s '
                          f'{sorted(_KALIBR_TARGETS)} targets')
    keys, board_type = _KALIBR_TARGETS[kind]
    missing = sorted(set(keys) - set(target))
    if missing:
        raise ConfigError(f'{path}: a Kalibr {kind} target needs {missing}')
    if kind == 'checkerboard' and target['rowSpacingMeters'] != target['colSpacingMeters']:
        raise ConfigError(f'{path}: squares of {target["rowSpacingMeters"]} x '
                          f'{target["colSpacingMeters"]} m; this package takes square ones')
    return {'board_type': board_type, **{name: target[key] for key, name in keys.items()}}
