"""Event camera simulator: a printed checkerboard waved by hand in front of a known camera.

The scene is a planar checkerboard on a white card in front of a uniform background,
optionally with people walking past far behind it (:class:`PasserBy`).
The board's pose follows a smooth, hand-like trajectory (sums of sinusoids at a few
random frequencies per degree of freedom, plus tremor) that sweeps the board over the
whole field of view, tilts it and turns it in its plane.

Rendering casts every pixel's exact ray (the camera model's inverse, see
:mod:`ibec3_ros.core.camera`) onto the board plane and box-filters the pattern over the
pixel's footprint, so edges move continuously at sub-pixel steps. Renders are taken
often enough that the board moves at most ``max_step_px`` between two of them.

Events follow the usual DVS model: each pixel fires an ON (OFF) event whenever its log
intensity rose (fell) by its contrast threshold since its last event. Thresholds differ
per pixel (mismatch); crossing times are interpolated between renders (linearly in
intensity, which is exact for a box-filtered edge moving at constant speed); a pixel
cannot fire twice within its refractory period; background-activity noise and hot
pixels are added; timestamps are quantized to the sensor's clock (1 us for a DAVIS).
The sensor presets (:data:`SENSOR_PRESETS`) add what a real sensor does: a photoreceptor
low-pass whose cutoff scales with the intensity, ON thresholds above OFF ones, leak and
shot noise, timestamp jitter, a readout limit, and a lamp's flicker (the static scene's
events under it computed over a few periods and repeated).

Everything is seeded: one seed gives the same events on every machine.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from .camera import CameraModel
from .events import EventBatch

__all__ = [
    'BoardSpec', 'SensorSpec', 'MotionSpec', 'PasserBy', 'SimulationSpec', 'Trajectory',
    'LinearTrajectory', 'SimulationResult', 'passers_by',
    'PRESETS', 'SENSOR_PRESETS', 'preset', 'camera_scene', 'simulate', 'render_intensity',
    'scene_rays', 'board_object_points', 'rotation_matrix', 'PublishedLens', 'load_lenses',
]


@dataclass(frozen=True)
class BoardSpec:
    """A printed checkerboard.

    Attributes
    ----------
    cols, rows : int
        Inner corners per row and per column (OpenCV's pattern size is (cols, rows)).
    square_size_m : float
        Side of one square in metres.
    margin_m : float
        White border around the squares, metres.
    black, white : float
        Reflectances of the black squares and of the paper, in (0, 1].
    hand : bool
        A hand holds the card by its left edge: the thumb lies over the margin and part
        of the outer column of squares, palm and arm reach out of the card (skin
        reflectance 0.45; they move with the board).
    """

    cols: int = 8
    rows: int = 6
    square_size_m: float = 0.03
    margin_m: float = 0.025
    black: float = 0.12
    white: float = 0.80
    hand: bool = False


_SKIN = 0.45
_ARM_M = 0.15          # how far palm and arm reach out of the card, metres


def _hand_boxes(board: BoardSpec) -> list[tuple[float, float, float, float]]:
    """(u0, u1, v0, v1) boxes of the thumb and of palm and arm, board coordinates."""
    s, m = board.square_size_m, board.margin_m
    edge = -s - m
    middle = 0.5 * (board.rows - 1) * s
    return [(edge - 0.005, edge + m + 0.6 * s, middle - 0.011, middle + 0.011),
            (edge - _ARM_M, edge, middle - 0.045, middle + 0.045)]


@dataclass(frozen=True)
class SensorSpec:
    """Event sensor behaviour.

    Attributes
    ----------
    contrast_on, contrast_off : float
        Mean log-intensity thresholds of ON and OFF events.
    contrast_mismatch : float
        Standard deviation of the per-pixel thresholds around their means.
    refractory_s : float
        Minimum time between two events of one pixel, seconds.
    noise_rate_hz : float
        Background activity per pixel, events per second (random polarity and time).
    hot_pixels : int
        Number of pixels that fire regardless of the scene.
    hot_pixel_rate_hz : float
        Event rate of each hot pixel.
    clock_s : float
        Timestamp resolution, seconds.
    background : float
        Reflectance of the uniform scene behind the board.
    photoreceptor_hz : float
        Cutoff of the photoreceptor's first-order low-pass for a white (reflectance 1)
        pixel at ``illumination`` 1; it scales with the pixel's intensity, so dark
        pixels lag more (v2e, Hu et al. 2021: a few hundred Hz in a lit room, tens of Hz
        in dim light). 0: no low-pass (an ideal, instantaneous pixel).
    illumination : float
        Scene light relative to a lit office (1): scales the photoreceptor cutoff, and
        shot noise grows as it falls.
    leak_rate_hz : float
        Leak events per pixel per second (ON: the reference drifts; v2e: about 0.1 Hz).
    shot_noise_hz : float
        Shot-noise events per pixel per second at ``illumination`` 1, divided by the
        illumination (v2e: about 1 Hz in dim light).
    jitter_s : float
        Standard deviation of Gaussian timestamp jitter, seconds.
    max_rate_eps : float
        Readout limit, events per second (the DAVIS346 data sheet: 12 M): events beyond
        it wait their turn (their timestamps are delayed). 0: no limit.
    flicker_hz : float
        Flicker frequency of the light, Hz: twice the mains frequency (100 Hz on 50 Hz
        grids, 120 Hz on 60 Hz ones). 0: steady light.
    flicker_depth : float
        Modulation depth m of the light, I(t) = I (1 + m sin(2 pi f t)), in [0, 1)
        (IEEE 1789's "percent flicker" / 100: a few % for good LED drivers, 0.1-0.4 for
        fluorescent tubes on magnetic ballasts and cheap LED lamps).
    """

    contrast_on: float = 0.50
    contrast_off: float = 0.50
    contrast_mismatch: float = 0.03
    refractory_s: float = 50e-6
    noise_rate_hz: float = 0.2
    hot_pixels: int = 8
    hot_pixel_rate_hz: float = 300.0
    clock_s: float = 1e-6
    background: float = 0.30
    photoreceptor_hz: float = 0.0
    illumination: float = 1.0
    leak_rate_hz: float = 0.0
    shot_noise_hz: float = 0.0
    jitter_s: float = 0.0
    max_rate_eps: float = 0.0
    flicker_hz: float = 0.0
    flicker_depth: float = 0.0


# Sensor behaviours (``ibec3 simulate --sensor``). ``ideal`` is the idealized DVS every
# figure before them used. ``indoor`` and ``dim`` follow v2e's (Hu et al. 2021) typical
# values and the DAVIS346 data sheet: thresholds about 0.2-0.35 with 0.03-0.05 mismatch,
# ON thresholds higher than OFF ones (the real DAVIS346 recording of ../shared/data has
# 37 % ON events: c_off / (c_on + c_off) = 0.37), refractory 0.1-0.5 ms, photoreceptor
# cutoff a few hundred Hz indoors and tens of Hz in dim light, leak 0.1 Hz, shot noise
# up to a few Hz per pixel in the dark, 12 M events/s readout. ``flicker`` is ``indoor``
# under a lamp flickering at 100 Hz with depth 0.35 (a fluorescent tube on a magnetic
# ballast): every pixel of the scene fires at fixed phases of each flicker period.
# ``busy`` is ``indoor`` with people walking past behind the board (:func:`passers_by`).
_INDOOR = SensorSpec(contrast_on=0.34, contrast_off=0.20, contrast_mismatch=0.04,
                     refractory_s=100e-6, noise_rate_hz=0.5, hot_pixels=20,
                     photoreceptor_hz=300.0, illumination=1.0, leak_rate_hz=0.1,
                     shot_noise_hz=0.2, jitter_s=50e-6, max_rate_eps=12e6)
SENSOR_PRESETS: dict[str, SensorSpec] = {
    'ideal': SensorSpec(),
    'indoor': _INDOOR,
    'dim': SensorSpec(contrast_on=0.34, contrast_off=0.20, contrast_mismatch=0.05,
                      refractory_s=300e-6, noise_rate_hz=0.5, hot_pixels=20,
                      photoreceptor_hz=300.0, illumination=0.15, leak_rate_hz=0.1,
                      shot_noise_hz=0.2, jitter_s=200e-6, max_rate_eps=12e6),
    'flicker': replace(_INDOOR, flicker_hz=100.0, flicker_depth=0.35),
    'busy': _INDOOR,
}


@dataclass(frozen=True)
class MotionSpec:
    """Hand-like waving of the board.

    Attributes
    ----------
    distance_m : (float, float)
        Range of the board's distance from the camera, metres.
    sweep : float
        Fraction of the half field of view the board centre sweeps (1 reaches the
        image border).
    sweep_center : (float, float)
        Centre of the sweep, as fractions of the half field of view along x and y
        (0, 0: the image centre; (0.5, 0.5) with a sweep of 0.4 keeps the board in the
        lower right quarter).
    sweep_hz : (float, float)
        Range of the main waving frequencies, Hz.
    tilt_deg : float
        Peak tilt of the board out of the image plane, degrees.
    roll_deg : float
        Peak in-plane rotation of the board, degrees (on top of ``roll_offset_deg``).
    roll_offset_deg : float
        Mean in-plane rotation, degrees.
    tremor_m : float
        Amplitude of the hand's tremor (about 8 Hz), metres.
    """

    distance_m: tuple[float, float] = (0.33, 0.7)
    sweep: float = 0.85
    sweep_center: tuple[float, float] = (0.0, 0.0)
    sweep_hz: tuple[float, float] = (0.5, 1.3)
    tilt_deg: float = 30.0
    roll_deg: float = 25.0
    roll_offset_deg: float = 10.0
    tremor_m: float = 0.0006


@dataclass(frozen=True)
class PasserBy:
    """A person walking past far behind the board: a dark silhouette (torso and head)
    crossing the image from one side to the other, hidden where the board is in front.

    At a few metres behind the board, the silhouette is drawn in image coordinates
    (its own perspective and the lens's distortion of it do not matter to a calibration).

    Attributes
    ----------
    enter_s : float
        When its leading side reaches the image border, seconds.
    speed_px_s : float
        Horizontal image speed, px/s; positive walks left to right.
    width_px : float
        Width of the torso (shoulders), pixels; the head is 0.45 of it.
    reflectance : float
        Of the clothes and hair (dark: 0.08-0.15).
    """

    enter_s: float
    speed_px_s: float
    width_px: float
    reflectance: float = 0.10

    def boxes(self, t: float, width: int, height: int
              ) -> list[tuple[float, float, float, float]]:
        """(x0, x1, y0, y1) pixel boxes of torso and head at time ``t`` (seconds)."""
        start = -self.width_px if self.speed_px_s > 0 else float(width)
        left = start + self.speed_px_s * (t - self.enter_s)
        head = 0.45 * self.width_px
        middle = left + 0.5 * self.width_px
        return [(left, left + self.width_px, 0.36 * height, height + 1.0),
                (middle - 0.5 * head, middle + 0.5 * head, 0.12 * height, 0.34 * height)]


def passers_by(camera: CameraModel, duration_s: float, seed: int, *,
               every_s: float = 5.0) -> tuple[PasserBy, ...]:
    """People walking past 2-4 m behind the board, one every ``every_s`` on average
    (their entries jittered), at 0.8-1.6 m/s in either direction, 0.45 m shoulders:
    image speeds and widths follow from the camera's focal length."""
    rng = np.random.default_rng([seed, 0x9A55])
    count = max(1, int(round(duration_s / every_s)))
    out = []
    for k in range(count):
        distance_m = rng.uniform(2.0, 4.0)
        speed_px_s = rng.uniform(0.8, 1.6) * camera.fx / distance_m * rng.choice([-1, 1])
        enter_s = (k + rng.uniform(0.0, 0.8)) * duration_s / count
        out.append(PasserBy(float(enter_s), float(speed_px_s),
                            float(0.45 * camera.fx / distance_m),
                            float(rng.uniform(0.08, 0.15))))
    return tuple(out)


def _scene_behind(spec: SimulationSpec, t: float, roi: tuple[int, int, int, int]
                  ) -> np.ndarray | float:
    """Reflectance behind the board in a pixel rectangle at time ``t``: the background,
    and the people passing (box-filtered over one pixel); a float if there are none."""
    background = spec.sensor.background
    if not spec.passers_by:
        return background
    x0, y0, x1, y1 = roi
    xs = np.arange(x0, x1, dtype=np.float32)[None, :] + np.float32(0.5)
    ys = np.arange(y0, y1, dtype=np.float32)[:, None] + np.float32(0.5)
    one = np.float32(1.0)
    scene = np.full((y1 - y0, x1 - x0), background, np.float32)
    for person in spec.passers_by:
        cover = np.zeros_like(scene)
        for a, b, c, d in person.boxes(t, spec.camera.width, spec.camera.height):
            cover = np.maximum(cover, _box_filtered_interval(xs, one, a, b)
                               * _box_filtered_interval(ys, one, c, d))
        scene = cover * np.float32(person.reflectance) + (1 - cover) * scene
    return scene


def _passer_rois(spec: SimulationSpec, t_prev: float, t_now: float
                 ) -> list[tuple[int, int, int, int]]:
    """Pixel rectangles (x0, y0, x1, y1) the people passing cover at either time."""
    W, H = spec.camera.width, spec.camera.height
    out = []
    for person in spec.passers_by:
        corners = np.array([(x, y) for a, b, c, d in person.boxes(t_prev, W, H)
                            + person.boxes(t_now, W, H) for x, y in ((a, c), (b, d))])
        roi = _event_roi(corners, np.empty((0, 2)), W, H, pad=2)
        if roi is not None:
            out.append(roi)
    return out


@dataclass(frozen=True)
class SimulationSpec:
    """Everything a simulation needs; with the seed, it defines the output exactly."""

    camera: CameraModel
    board: BoardSpec = field(default_factory=BoardSpec)
    sensor: SensorSpec = field(default_factory=SensorSpec)
    motion: MotionSpec = field(default_factory=MotionSpec)
    duration_s: float = 10.0
    seed: int = 0
    max_step_px: float = 0.5
    t0_ns: int = 1_700_000_000_000_000_000
    name: str = 'custom'
    passers_by: tuple[PasserBy, ...] = ()


def _davis346(K: list[list[float]], D: list[float], model: str) -> CameraModel:
    return CameraModel(346, 260, np.array(K, dtype=float), np.array(D, dtype=float), model)


PRESETS: dict[str, SimulationSpec] = {
    # The paper's DAVIS346 lens (its frame-based ground truth, Table 1).
    'davis346_paper': SimulationSpec(
        camera=_davis346([[292.0, 0, 163.0], [0, 293.0, 130.0], [0, 0, 1]],
                         [-0.43, 0.21, 0.0012, -0.0008, -0.04], 'plumb_bob'),
        name='davis346_paper'),
    # A wide lens with fisheye-like distortion (OpenCV's equidistant model).
    'davis346_fisheye': SimulationSpec(
        camera=_davis346([[168.0, 0, 170.5], [0, 168.5, 127.0], [0, 0, 1]],
                         [0.035, -0.012, 0.006, -0.002], 'equidistant'),
        motion=MotionSpec(distance_m=(0.28, 0.48), tilt_deg=30.0),
        name='davis346_fisheye'),
    # A longer lens with mild distortion and a decentred principal point.
    'davis346_narrow': SimulationSpec(
        camera=_davis346([[415.0, 0, 178.0], [0, 414.0, 124.0], [0, 0, 1]],
                         [-0.12, 0.06, -0.0015, 0.0010, 0.0], 'plumb_bob'),
        motion=MotionSpec(distance_m=(0.65, 1.05)),
        name='davis346_narrow'),
    # The largest sensors: a Prophesee EVK4 HD (IMX636, 1280 x 720, 4.86 um pixels) with
    # a 5.3 mm lens, and a GenX320 (320 x 320, 6.3 um) with a 2 mm lens. They exist for
    # throughput tests; their sensor is the same idealized DVS as the DAVIS346's.
    'prophesee_hd': SimulationSpec(
        camera=CameraModel(1280, 720, np.array([[1100.0, 0, 645.0], [0, 1100.0, 355.0],
                                                [0, 0, 1]]),
                           np.array([-0.12, 0.09, 0.0005, -0.0004, 0.0]), 'plumb_bob'),
        motion=MotionSpec(distance_m=(0.5, 0.95)), name='prophesee_hd'),
    'prophesee_genx320': SimulationSpec(
        camera=CameraModel(320, 320, np.array([[300.0, 0, 161.0], [0, 300.0, 158.0],
                                               [0, 0, 1]]),
                           np.array([-0.25, 0.08, 0.0008, 0.0005, 0.0]), 'plumb_bob'),
        motion=MotionSpec(distance_m=(0.3, 0.6)), name='prophesee_genx320'),
}


def preset(name: str, *, sensor: str | None = None, **overrides) -> SimulationSpec:
    """Return a named preset, with fields replaced by ``overrides`` (e.g. duration_s, seed);
    ``sensor`` names a :data:`SENSOR_PRESETS` behaviour (default: the preset's own)."""
    try:
        spec = PRESETS[name]
    except KeyError:
        raise ValueError(f'unknown simulation preset {name!r}; choose one of {sorted(PRESETS)}')
    return _with_sensor(spec, sensor, overrides)


def _with_sensor(spec: SimulationSpec, sensor: str | None, overrides: dict) -> SimulationSpec:
    """``spec`` with ``overrides``, and with the sensor behaviour ``sensor`` (a
    :data:`SENSOR_PRESETS` name, or None to keep the spec's own)."""
    if sensor is not None:
        if sensor not in SENSOR_PRESETS:
            raise ValueError(f'unknown sensor preset {sensor!r}; choose one of '
                             f'{sorted(SENSOR_PRESETS)}')
        background = spec.sensor.background
        overrides.setdefault('sensor', replace(SENSOR_PRESETS[sensor], background=background))
        if sensor != 'ideal':
            # A matte print (less contrast than the ideal board's), held by hand.
            overrides.setdefault('board', replace(spec.board, black=0.10, white=0.65,
                                                  hand=True))
            overrides.setdefault('name', f'{spec.name}_{sensor}')
        if sensor == 'busy':
            overrides.setdefault('passers_by', passers_by(
                spec.camera, overrides.get('duration_s', spec.duration_s),
                overrides.get('seed', spec.seed)))
    return replace(spec, **overrides)


def camera_scene(camera: CameraModel, *, name: str = 'custom', sensor: str | None = None,
                 board: BoardSpec | None = None, fill: tuple[float, float] = (0.33, 0.69),
                 motion: MotionSpec | None = None, **overrides) -> SimulationSpec:
    """A hand-waved board that suits any camera: its resolution and focal length.

    The board is waved between the distances at which its squares span ``fill`` (far,
    near) of the image width at the image centre (without the lens's distortion, which
    shrinks it a little more): (0.33, 0.69) is what the DAVIS346
    preset with the paper's lens gives (0.33-0.7 m, f = 292 px). So the board's size in
    pixels, and with it the image speeds and event rates, scale with the sensor.

    Parameters
    ----------
    camera : CameraModel
    name : str
    sensor : str, optional
        A :data:`SENSOR_PRESETS` name.
    board : BoardSpec, optional
        Default: 8 x 6 inner corners of 3 cm.
    fill : (float, float)
        Share of the image width the board's squares span at the farthest and the
        nearest distance.
    motion : MotionSpec, optional
        Everything of the waving but the distances (which ``fill`` sets).
    **overrides
        Other :class:`SimulationSpec` fields (duration_s, seed, ...).
    """
    board = board or BoardSpec()
    motion = motion or MotionSpec()
    width_m = (board.cols + 1) * board.square_size_m
    focal = 0.5 * (camera.fx + camera.fy)
    far, near = (focal * width_m / (share * camera.width) for share in fill)
    spec = SimulationSpec(camera=camera, board=board,
                          motion=replace(motion, distance_m=(float(near), float(far))),
                          name=name)
    return _with_sensor(spec, sensor, overrides)


@dataclass(frozen=True)
class PublishedLens:
    """A published calibration of a real camera (see :func:`load_lenses`).

    Attributes
    ----------
    name : str
    sensor : str
        What the source says the camera is.
    camera : CameraModel
    source : str
        repository@commit:path the numbers were copied from.
    """

    name: str
    sensor: str
    camera: CameraModel
    source: str


def _published_model(entry: dict) -> tuple[str, list[float]]:
    """(distortion model, coefficients in its order) of one lens-list entry."""
    model = str(entry['model']).lower()
    dist = [float(d) for d in entry.get('dist') or []]
    if not dist and 'dist_as_printed_k1_k2_k3_p1_p2' in entry:
        # The IBEC3 paper's row: its header says k1 k2 k3 p1 p2, its text k1 k2 p1 p2 k3;
        # a k3 of 0.000 beside a last value of -0.233 reads as the latter.
        dist = [float(d) for d in entry['dist_as_printed_k1_k2_k3_p1_p2']]
    if model.startswith(('equidistant', 'kb4')):
        return 'equidistant', dist
    if model.startswith(('plumb_bob', 'radtan', 'pinhole')):
        return 'plumb_bob', dist
    raise ValueError(f'lens {entry.get("name")!r}: unknown model {entry["model"]!r}')


def load_lenses(path, *, event_cameras_only: bool = True) -> list[PublishedLens]:
    """Published calibrations of real cameras from a YAML list (the conventions of
    ``shared/data/lens_zoo/lenses.yaml``: ``K`` as [fx, fy, cx, cy] for ``width`` x
    ``height``, ``dist`` in the source's order, ``model`` plumb_bob / radtan / pinhole
    or equidistant / kb4).

    ``event_cameras_only`` leaves out the frame cameras of event-camera rigs (their
    ``sensor`` says "frame camera").
    """
    import yaml
    with open(path, encoding='utf-8') as handle:
        entries = yaml.safe_load(handle)
    lenses = []
    for entry in entries:
        if event_cameras_only and 'frame camera' in str(entry.get('sensor', '')):
            continue
        model, dist = _published_model(entry)
        fx, fy, cx, cy = (float(v) for v in entry['K'])
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        camera = CameraModel(int(entry['width']), int(entry['height']), K, np.array(dist),
                             model)
        lenses.append(PublishedLens(str(entry['name']), str(entry.get('sensor', '')), camera,
                                    str(entry.get('source', ''))))
    return lenses


def board_object_points(board: BoardSpec) -> np.ndarray:
    """Inner corners of the board in its own frame, row-major, metres.

    Returns
    -------
    (rows * cols, 3) float64 ndarray
        (i * square, j * square, 0) for row j, column i.
    """
    j, i = np.mgrid[0:board.rows, 0:board.cols]
    pts = np.zeros((board.rows * board.cols, 3))
    pts[:, 0] = i.ravel() * board.square_size_m
    pts[:, 1] = j.ravel() * board.square_size_m
    return pts


def rotation_matrix(rx: float, ry: float, rz: float) -> np.ndarray:
    """Rotation matrix Rz @ Ry @ Rx for angles in radians."""
    cx, sx = np.cos(rx), np.sin(rx)
    cy, sy = np.cos(ry), np.sin(ry)
    cz, sz = np.cos(rz), np.sin(rz)
    r_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    r_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    r_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return r_z @ r_y @ r_x


class _TrajectoryBase:
    """Shared geometry of trajectories: subclasses define :meth:`pose`."""

    spec: SimulationSpec

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def project_corners(self, t: float) -> np.ndarray:
        """True image positions of the board's inner corners at time ``t``, (K, 2) pixels."""
        R, T = self.pose(t)
        pts = board_object_points(self.spec.board) @ R.T + T
        return self.spec.camera.project(pts)

    def outline_points(self, t: float) -> np.ndarray:
        """Image points along the outline of the whole card (for render bounds), (M, 2)."""
        b = self.spec.board
        s = b.square_size_m
        u0, u1 = -s - b.margin_m - (_ARM_M if b.hand else 0.0), b.cols * s + b.margin_m
        v0, v1 = -s - b.margin_m, b.rows * s + b.margin_m
        k = np.linspace(0, 1, 9)
        border = np.concatenate([
            np.stack([u0 + (u1 - u0) * k, np.full_like(k, v0)], 1),
            np.stack([u0 + (u1 - u0) * k, np.full_like(k, v1)], 1),
            np.stack([np.full_like(k, u0), v0 + (v1 - v0) * k], 1),
            np.stack([np.full_like(k, u1), v0 + (v1 - v0) * k], 1)])
        R, T = self.pose(t)
        pts = np.concatenate([border, np.zeros((border.shape[0], 1))], 1) @ R.T + T
        if np.any(pts[:, 2] <= 1e-3):
            return np.empty((0, 2))
        return self.spec.camera.project(pts)


class LinearTrajectory(_TrajectoryBase):
    """A board gliding at constant velocity, for tests with a known image-plane motion.

    Parameters
    ----------
    spec : SimulationSpec
    R : (3, 3) ndarray
        Fixed orientation (board to camera).
    T0 : (3,) ndarray
        Position of the board origin at t = 0, metres.
    velocity_m_s : (3,) ndarray
        Constant velocity, metres per second.
    """

    def __init__(self, spec: SimulationSpec, R: np.ndarray, T0: np.ndarray,
                 velocity_m_s: np.ndarray) -> None:
        self.spec = spec
        self.R = np.asarray(R, dtype=float)
        self.T0 = np.asarray(T0, dtype=float)
        self.velocity_m_s = np.asarray(velocity_m_s, dtype=float)

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self.R, self.T0 + t * self.velocity_m_s


class Trajectory(_TrajectoryBase):
    """Board pose as a smooth function of time: board frame to camera frame.

    The board's centre moves in angle (so it sweeps the field of view at any distance)
    and in distance; the board turns about its centre.
    """

    def __init__(self, spec: SimulationSpec, rng: np.random.Generator) -> None:
        self.spec = spec
        m = spec.motion
        cam = spec.camera
        b = spec.board
        self.center_board = np.array([(b.cols - 1) * b.square_size_m / 2,
                                      (b.rows - 1) * b.square_size_m / 2, 0.0])
        # Half field of view in normalized coordinates along x and y (through the edges).
        xs, _ = cam.undistort_normalized(np.array([0.0, cam.width - 1.0]),
                                         np.array([cam.cy, cam.cy]))
        _, ys = cam.undistort_normalized(np.array([cam.cx, cam.cx]),
                                         np.array([0.0, cam.height - 1.0]))
        self.half_fov = np.array([np.abs(xs).min(), np.abs(ys).min()])
        self.cam_center = np.array([
            0.5 * (xs[0] + xs[1]), 0.5 * (ys[0] + ys[1])])

        def waves(count: int, lo: float, hi: float) -> list[tuple[float, float, float]]:
            freqs = rng.uniform(lo, hi, count)
            phases = rng.uniform(0, 2 * np.pi, count)
            weights = rng.uniform(0.5, 1.0, count)
            weights = weights / weights.sum()
            return list(zip(freqs, phases, weights))

        lo, hi = m.sweep_hz
        self._waves = {
            'x': waves(3, lo, hi), 'y': waves(3, lo, hi),
            'z': waves(2, 0.1, 0.35),
            'rx': waves(2, 0.15, 0.5), 'ry': waves(2, 0.15, 0.5), 'rz': waves(2, 0.1, 0.4),
        }
        self._tremor = [waves(2, 6.0, 10.0) for _ in range(3)]

    @staticmethod
    def _eval(waves: list[tuple[float, float, float]], t: float) -> float:
        return float(sum(w * np.sin(2 * np.pi * f * t + ph) for f, ph, w in waves))

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Board pose at time ``t`` (seconds from the start).

        Returns
        -------
        R : (3, 3) ndarray
            Rotation from board frame to camera frame.
        T : (3,) ndarray
            Position of the board frame's origin in the camera frame, metres.
        """
        m = self.spec.motion
        d_lo, d_hi = m.distance_m
        z = d_lo + (d_hi - d_lo) * 0.5 * (1 + self._eval(self._waves['z'], t))
        # Normalized sweep (shrinks with the board's apparent size so it stays mostly
        # in view), then back to metres at distance z.
        sx, sy = m.sweep_center
        ax = self.cam_center[0] + self.half_fov[0] * (
            sx + m.sweep * self._eval(self._waves['x'], t))
        ay = self.cam_center[1] + self.half_fov[1] * (
            sy + m.sweep * self._eval(self._waves['y'], t))
        tremor = np.array([m.tremor_m * self._eval(w, t) for w in self._tremor])
        center_cam = np.array([ax * z, ay * z, z]) + tremor
        tilt = np.radians(m.tilt_deg)
        rx = tilt * self._eval(self._waves['rx'], t)
        ry = tilt * self._eval(self._waves['ry'], t)
        rz = np.radians(m.roll_offset_deg) + np.radians(m.roll_deg) * self._eval(
            self._waves['rz'], t)
        R = rotation_matrix(rx, ry, rz)
        T = center_cam - R @ self.center_board
        return R, T


def _box_filtered_square_wave(u: np.ndarray, width: np.ndarray, period: float) -> np.ndarray:
    """Box filter of the +-1 square wave sign(sin(pi u / half_period)) over ``width``.

    Uses the wave's integral, a triangle wave, so the filter is exact and cheap.
    """
    inv = np.float32(1.0 / period)
    period = np.float32(period)

    def tri(x):  # distance to the nearest multiple of the period
        return np.abs(x - period * np.rint(x * inv))

    w = np.maximum(width, np.float32(1e-9))
    return (tri(u + w / 2) - tri(u - w / 2)) / w


def _box_filtered_interval(u: np.ndarray, width: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Fraction of [u - width/2, u + width/2] inside [lo, hi]."""
    w = np.maximum(width, np.float32(1e-9))
    half = w / 2
    overlap = np.minimum(u + half, np.float32(hi)) - np.maximum(u - half, np.float32(lo))
    return np.clip(overlap / w, 0.0, 1.0)


def _board_reflectance(u: np.ndarray, v: np.ndarray, wu: np.ndarray, wv: np.ndarray,
                       board: BoardSpec, background: np.ndarray | float) -> np.ndarray:
    """Box-filtered reflectance at board coordinates (u, v) with footprint (wu, wv), metres;
    ``background`` (a float or an array shaped like u) where the card is not."""
    s = board.square_size_m
    # Squares span [-s, cols*s] x [-s, rows*s]; corner (0, 0) is the first inner corner.
    checker = _box_filtered_square_wave(u, wu, 2 * s) * _box_filtered_square_wave(v, wv, 2 * s)
    inside_pattern = (_box_filtered_interval(u, wu, -s, board.cols * s)
                      * _box_filtered_interval(v, wv, -s, board.rows * s))
    m = board.margin_m
    inside_card = (_box_filtered_interval(u, wu, -s - m, board.cols * s + m)
                   * _box_filtered_interval(v, wv, -s - m, board.rows * s + m))
    mid = 0.5 * (board.white + board.black)
    amp = 0.5 * (board.white - board.black)
    # The (0, 0) corner has a black square at its top left: sign flips with the wave.
    paper = inside_pattern * (mid - amp * checker) + (1 - inside_pattern) * board.white
    scene = inside_card * paper + (1 - inside_card) * background
    if board.hand:
        hand = np.zeros_like(scene)
        for a, b, c, d in _hand_boxes(board):
            hand = np.maximum(hand, _box_filtered_interval(u, wu, a, b)
                              * _box_filtered_interval(v, wv, c, d))
        scene = hand * _SKIN + (1 - hand) * scene
    return scene


def render_intensity(spec: SimulationSpec, R: np.ndarray, T: np.ndarray,
                     rays: np.ndarray | None = None,
                     roi: tuple[int, int, int, int] | None = None,
                     t: float = 0.0) -> np.ndarray:
    """Render the scene's reflectance for one board pose.

    Parameters
    ----------
    spec : SimulationSpec
    R, T : ndarray
        Board pose (board to camera), see :meth:`Trajectory.pose`.
    rays : (H, W, 3) ndarray, optional
        Pixel rays of ``spec.camera`` (computed if not given).
    roi : (x0, y0, x1, y1), optional
        Render only this pixel rectangle (exclusive ends).
    t : float
        Time, seconds: where the people passing behind the board are.

    Returns
    -------
    (y1 - y0, x1 - x0) float32 ndarray
        Reflectance in (0, 1].
    """
    cam = spec.camera
    if rays is None:
        rays = scene_rays(cam)
    x0, y0, x1, y1 = roi if roi is not None else (0, 0, cam.width, cam.height)
    r = rays[y0:y1, x0:x1].astype(np.float32, copy=False)
    # Ray-plane intersection in board coordinates: q = R^T r, c = R^T T.
    q = r @ R.astype(np.float32)
    c = (R.T @ T).astype(np.float32)
    qz = q[..., 2]
    valid = qz * c[2] > 1e-9
    if not valid.all():
        qz = np.where(valid, qz, np.float32(1.0))
    lam = c[2] / qz
    u = lam * q[..., 0] - c[0]
    v = lam * q[..., 1] - c[1]
    wu, wv = _footprint(u, v)
    behind = _scene_behind(spec, t, (x0, y0, x1, y1))
    refl = _board_reflectance(u, v, wu, wv, spec.board, behind)
    if not valid.all():
        refl = np.where(valid, refl, np.float32(behind) if np.isscalar(behind) else behind)
    return refl.astype(np.float32, copy=False)


def scene_rays(camera: CameraModel) -> np.ndarray:
    """The viewing ray of every pixel, (H, W, 3) float64 unit vectors, NaN where the
    model has none.

    A fitted lens polynomial may turn back in the image's outermost corners (as OpenCV
    fits of real lenses often do where their board never was); taken as the truth, no
    ray reaches the pixels beyond the fold, so they see nothing and never fire (like the
    dark corners outside a lens's image circle).
    """
    rays = camera.pixel_rays()
    valid = camera.valid_mask(step_px=1)
    if valid.all():
        return rays
    rays = rays.copy()
    rays[~valid] = np.nan
    return rays


def _footprint(u: np.ndarray, v: np.ndarray) -> tuple[np.float32, np.float32]:
    """Typical extent of one pixel in board coordinates u and v (|d/dx| + |d/dy|).

    One value per image (the median over a sparse grid) is enough: the footprint only
    sets how soft the rendered edges are, not where they are.
    """
    if u.shape[0] < 3 or u.shape[1] < 3:
        return np.float32(1e-3), np.float32(1e-3)
    su = u[::4, ::4]
    sv = v[::4, ::4]
    h = 1.0 / 4.0
    du = np.abs(np.diff(su, axis=1))[:-1, :] + np.abs(np.diff(su, axis=0))[:, :-1]
    dv = np.abs(np.diff(sv, axis=1))[:-1, :] + np.abs(np.diff(sv, axis=0))[:, :-1]
    # Pixels without a ray (beyond a lens model's fold) have no footprint.
    du, dv = du[np.isfinite(du)], dv[np.isfinite(dv)]
    if du.size == 0 or dv.size == 0:
        return np.float32(1e-3), np.float32(1e-3)
    return np.float32(np.median(du) * h), np.float32(np.median(dv) * h)


@dataclass
class SimulationResult:
    """Output of :func:`simulate`.

    Attributes
    ----------
    events : EventBatch
        All events, time-sorted, times relative to ``spec.t0_ns``.
    spec : SimulationSpec
    trajectory : Trajectory or LinearTrajectory
        The board's motion (ground truth poses and corners at any time).
    renders : int
        Number of rendered images.
    """

    events: EventBatch
    spec: SimulationSpec
    trajectory: _TrajectoryBase
    renders: int

    @property
    def camera(self) -> CameraModel:
        return self.spec.camera


def _render_times(traj: Trajectory, duration_s: float, max_step_px: float) -> np.ndarray:
    """Render times such that the board moves at most ``max_step_px`` between renders."""
    probe_dt = 1e-3
    times = np.arange(0.0, duration_s + probe_dt, probe_dt)
    pts = [traj.outline_points(t) for t in times]
    speeds = np.zeros(times.size)
    for k in range(times.size - 1):
        a, b = pts[k], pts[k + 1]
        if a.size and b.size:
            speeds[k] = np.max(np.hypot(*(b - a).T)) / probe_dt
    speeds[-1] = speeds[-2] if speeds.size > 1 else 0.0
    # Steps per probe interval; at least one render per millisecond.
    steps = np.maximum(1, np.ceil(speeds * probe_dt / max_step_px)).astype(int)
    out = [times[k] + probe_dt * np.arange(steps[k]) / steps[k] for k in range(times.size - 1)]
    out.append(np.array([times[-1]]))
    t = np.concatenate(out)
    return t[t <= duration_s]


def _event_roi(a: np.ndarray, b: np.ndarray, width: int, height: int, pad: int = 3):
    pts = np.concatenate([a, b]) if a.size and b.size else (a if a.size else b)
    if pts.size == 0:
        return None
    x0 = int(np.clip(np.floor(pts[:, 0].min()) - pad, 0, width))
    x1 = int(np.clip(np.ceil(pts[:, 0].max()) + pad + 1, 0, width))
    y0 = int(np.clip(np.floor(pts[:, 1].min()) - pad, 0, height))
    y1 = int(np.clip(np.ceil(pts[:, 1].max()) + pad + 1, 0, height))
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


def pixel_thresholds(sensor: SensorSpec, shape: tuple[int, int], rng: np.random.Generator
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Each pixel's ON and OFF thresholds (log intensity, at least 0.05), two (H, W)
    float32 arrays drawn in that order."""
    c_on = np.maximum(0.05, rng.normal(sensor.contrast_on, sensor.contrast_mismatch, shape))
    c_off = np.maximum(0.05, rng.normal(sensor.contrast_off, sensor.contrast_mismatch, shape))
    return c_on.astype(np.float32), c_off.astype(np.float32)


# Phase samples per flicker period, warm-up periods and periods of the repeating pattern
# in :func:`_flicker_events`.
_FLICKER_SAMPLES = 128
_FLICKER_WARMUP = 6
_FLICKER_PATTERN = 4


def _flicker_events(sensor: SensorSpec, c_on: np.ndarray, c_off: np.ndarray,
                    duration_s: float, rng: np.random.Generator
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Events of the static scene under flickering light, every pixel, (x, y, t, p).

    The light's flicker adds log(1 + m sin(2 pi f t)) to every pixel's log intensity,
    whatever its reflectance; the photoreceptor low-pass (cutoff scaling with the
    instantaneous intensity, as for the board) follows it. Each pixel's events are
    computed with its own thresholds and a random reference level for a few periods
    until they repeat, and that pattern is tiled over the recording. The scene is the
    background everywhere: over the board its flicker events are superposed on the
    board's own events (the pixel's reference level is not shared between the two, an
    approximation).
    """
    period = 1.0 / sensor.flicker_hz
    n_steps = _FLICKER_SAMPLES * (_FLICKER_WARMUP + _FLICKER_PATTERN)
    dt = period / _FLICKER_SAMPLES
    t = np.arange(n_steps + 1) * dt
    light = 1.0 + sensor.flicker_depth * np.sin(2 * np.pi * sensor.flicker_hz * t)
    target = np.log(sensor.background * light)
    if sensor.photoreceptor_hz > 0:
        omega = 2 * np.pi * sensor.photoreceptor_hz * sensor.illumination
        lp = np.empty_like(target)
        lp[0] = target.mean()
        alpha = 1 - np.exp(-omega * sensor.background * light * dt)
        for k in range(1, target.size):   # one signal for all pixels: n_steps scalars
            lp[k] = lp[k - 1] + alpha[k] * (target[k] - lp[k - 1])
    else:
        lp = target
    h, w = c_on.shape
    ref = lp[0] - rng.uniform(0, 1, (h, w)).astype(np.float32) * c_off
    first = _FLICKER_SAMPLES * _FLICKER_WARMUP
    xs, ys, ts, ps = [], [], [], []
    for k in range(1, target.size):
        delta = np.float32(lp[k]) - ref
        n_on = np.floor(delta / c_on)
        n_off = np.floor(-delta / c_off)
        # Steps are small (about a tenth of a threshold): at most a few events each.
        fire_on = n_on > 0
        fire_off = n_off > 0
        if fire_on.any():
            ref[fire_on] += n_on[fire_on] * c_on[fire_on]
        if fire_off.any():
            ref[fire_off] -= n_off[fire_off] * c_off[fire_off]
        if k > first:
            for mask, pol in ((fire_on, 1), (fire_off, -1)):
                yy, xx = np.nonzero(mask)
                if yy.size:
                    xs.append(xx.astype(np.uint16))
                    ys.append(yy.astype(np.uint16))
                    ts.append(np.full(yy.size, t[k] - t[first] - 0.5 * dt))
                    ps.append(np.full(yy.size, pol, np.int8))
    if not xs:
        empty = np.zeros(0)
        return empty.astype(np.uint16), empty.astype(np.uint16), empty, empty.astype(np.int8)
    x, y, tp, p = (np.concatenate(a) for a in (xs, ys, ts, ps))
    span = _FLICKER_PATTERN * period
    reps = int(np.ceil(duration_s / span))
    offsets = rng.uniform(0, span)   # the light's phase at the start of the recording
    t_all = (tp[None, :] + span * np.arange(reps)[:, None] - offsets).ravel()
    keep = (t_all >= 0) & (t_all <= duration_s)
    return (np.tile(x, reps)[keep], np.tile(y, reps)[keep], t_all[keep],
            np.tile(p, reps)[keep])


def simulate(spec: SimulationSpec, *, progress: Callable[[float], None] | None = None,
             trajectory: _TrajectoryBase | None = None) -> SimulationResult:
    """Simulate the events of a hand-waved checkerboard.

    Parameters
    ----------
    spec : SimulationSpec
    progress : callable, optional
        Called with the fraction done (0..1) now and then.
    trajectory : optional
        Board motion; defaults to the hand-like :class:`Trajectory` drawn from the seed.

    Returns
    -------
    SimulationResult
    """
    rng = np.random.default_rng(spec.seed)
    cam = spec.camera
    sensor = spec.sensor
    traj = Trajectory(spec, rng) if trajectory is None else trajectory
    rays = scene_rays(cam).astype(np.float32)
    H, W = cam.height, cam.width
    c_on, c_off = pixel_thresholds(sensor, (H, W), rng)

    times = _render_times(traj, spec.duration_s, spec.max_step_px)
    intensity = np.full((H, W), sensor.background, np.float32)
    R, T = traj.pose(times[0])
    intensity[:] = render_intensity(spec, R, T, rays)
    log_ref = np.log(intensity)
    # Random reference levels within one threshold, as after a long history of events.
    log_ref -= rng.uniform(0, 1, (H, W)).astype(np.float32) * c_off
    last_event = np.full((H, W), -1.0)
    outline_prev = traj.outline_points(times[0])

    # The photoreceptor: its output ``lp`` follows the log intensity ``log_int`` through a
    # first-order low-pass whose cutoff scales with the intensity; ``active`` marks the
    # pixels that have not caught up yet (they keep changing, and firing, off the board).
    lowpass = sensor.photoreceptor_hz > 0
    log_int = np.log(intensity)
    lp = log_int.copy()
    active = np.zeros((H, W), bool)
    omega = np.float32(2 * np.pi * sensor.photoreceptor_hz * sensor.illumination)

    chunks_x, chunks_y, chunks_t, chunks_p = [], [], [], []
    for k in range(1, times.size):
        t_prev, t_now = times[k - 1], times[k]
        outline = traj.outline_points(t_now)
        rois = [roi for roi in [_event_roi(outline_prev, outline, W, H)]
                + _passer_rois(spec, t_prev, t_now) if roi is not None]
        outline_prev = outline
        if not rois and not (lowpass and active.any()):
            continue
        R, T = traj.pose(t_now)
        changes = []
        for n_done, roi in enumerate(rois):
            x0, y0, x1, y1 = roi
            new = render_intensity(spec, R, T, rays, roi, t_now)
            old = intensity[y0:y1, x0:x1]
            # A pixel is rendered once per step: where rectangles overlap, the first
            # one's render (stored already) stands. Each render has its own footprint,
            # so a second one could soften the board's edges a little differently.
            for a0, b0, a1, b1 in rois[:n_done]:
                u0, v0, u1, v1 = max(x0, a0), max(y0, b0), min(x1, a1), min(y1, b1)
                if u1 > u0 and v1 > v0:
                    new[v0 - y0:v1 - y0, u0 - x0:u1 - x0] = old[v0 - y0:v1 - y0,
                                                                u0 - x0:u1 - x0]
            changed = new != old
            if lowpass:
                log_int[y0:y1, x0:x1] = np.log(new)
                active[y0:y1, x0:x1] |= changed
            else:
                r_c, c_c = np.nonzero(changed)
                changes.append((r_c + y0, c_c + x0, old[r_c, c_c], new[r_c, c_c]))
            intensity[y0:y1, x0:x1] = new
        if lowpass:
            rr, cc = np.nonzero(active)
            target = log_int[rr, cc]
            v_old = lp[rr, cc]
            alpha = 1 - np.exp(-omega * np.exp(target) * np.float32(t_now - t_prev))
            v_new = v_old + alpha * (target - v_old)
            lp[rr, cc] = v_new
            active[rr, cc] = np.abs(target - v_new) > 1e-3
        else:
            # Only pixels whose intensity changed can fire.
            rr, cc, i_old, i_new = (np.concatenate(part) for part in zip(*changes))
            v_old, v_new = i_old, np.log(i_new)
        if rr.size:
            ref = log_ref[rr, cc]
            d_on = c_on[rr, cc]
            d_off = c_off[rr, cc]
            delta = v_new - ref
            n_on = np.floor(delta / d_on).astype(np.int32)
            n_off = np.floor(-delta / d_off).astype(np.int32)
            fire = (n_on > 0) | (n_off > 0)
            if fire.any():
                rr, cc = rr[fire], cc[fire]
                n_on, n_off = n_on[fire], n_off[fire]
                ref, v_old_f = ref[fire], v_old[fire]
                v_new_f = v_new[fire] if lowpass else i_new[fire]
                counts = np.maximum(n_on, n_off)
                sign = np.where(n_on > 0, 1, -1).astype(np.int8)
                step = np.where(sign > 0, d_on[fire], -d_off[fire])
                idx = np.repeat(np.arange(rr.size), counts)
                m = np.arange(idx.size) - np.repeat(np.cumsum(counts) - counts, counts) + 1
                level = ref[idx] + m * step[idx]
                # Crossing times: linear in what moves linearly within a step, the
                # photoreceptor output, or without one the intensity (exact for a
                # box-filtered edge at constant speed); v_* hold intensities then.
                denom = (v_new_f - v_old_f)[idx]
                num = level - v_old_f[idx] if lowpass else np.exp(level) - v_old_f[idx]
                safe = np.where(np.abs(denom) > 1e-12, denom, np.float32(1.0))
                frac = np.where(np.abs(denom) > 1e-12, num / safe, 1.0)
                t_ev = t_prev + np.clip(frac, 0.0, 1.0) * (t_now - t_prev)
                ev_r, ev_c = rr[idx], cc[idx]
                # Refractory period: keep an event only if the pixel's previous kept event
                # is old enough. Events of one pixel within a step are equally spaced, so
                # keeping every k-th one from the first allowed one is exact for them.
                if sensor.refractory_s > 0:
                    spacing = (t_now - t_prev) / counts
                    stride = np.maximum(1, np.ceil(sensor.refractory_s / spacing)).astype(np.int64)
                    first_ok = t_ev >= last_event[ev_r, ev_c] + sensor.refractory_s
                    keep = first_ok & (((m - 1) % stride[idx]) == 0)
                    ev_r, ev_c, t_ev, ev_p = ev_r[keep], ev_c[keep], t_ev[keep], sign[idx][keep]
                else:
                    ev_p = sign[idx]
                chunks_x.append(ev_c.astype(np.uint16))
                chunks_y.append(ev_r.astype(np.uint16))
                chunks_t.append(t_ev)
                chunks_p.append(ev_p)
                if t_ev.size:
                    last_event[ev_r, ev_c] = t_ev
                log_ref[rr, cc] = ref + counts * step
        if progress is not None and k % 2000 == 0:
            progress(k / times.size)

    # Background activity and hot pixels.
    n_noise = rng.poisson(sensor.noise_rate_hz * H * W * spec.duration_s)
    noise_x = rng.integers(0, W, n_noise)
    noise_y = rng.integers(0, H, n_noise)
    noise_t = rng.uniform(0, spec.duration_s, n_noise)
    noise_p = rng.choice(np.array([-1, 1], np.int8), n_noise)
    hot_idx = rng.choice(H * W, size=min(sensor.hot_pixels, H * W), replace=False)
    hot_x, hot_y, hot_t, hot_p = [], [], [], []
    for h in hot_idx:
        n = rng.poisson(sensor.hot_pixel_rate_hz * spec.duration_s)
        hot_x.append(np.full(n, h % W))
        hot_y.append(np.full(n, h // W))
        hot_t.append(rng.uniform(0, spec.duration_s, n))
        hot_p.append(np.full(n, 1 if rng.uniform() < 0.5 else -1, np.int8))

    # Leak (ON) and shot noise (either polarity, more in dim light).
    n_leak = rng.poisson(sensor.leak_rate_hz * H * W * spec.duration_s)
    n_shot = rng.poisson(sensor.shot_noise_hz / max(sensor.illumination, 1e-3) * H * W
                         * spec.duration_s)
    extra_x = [rng.integers(0, W, n_leak), rng.integers(0, W, n_shot)]
    extra_y = [rng.integers(0, H, n_leak), rng.integers(0, H, n_shot)]
    extra_t = [rng.uniform(0, spec.duration_s, n_leak), rng.uniform(0, spec.duration_s, n_shot)]
    extra_p = [np.ones(n_leak, np.int8), rng.choice(np.array([-1, 1], np.int8), n_shot)]

    if sensor.flicker_hz > 0 and sensor.flicker_depth > 0:
        fx, fy, ft, fp = _flicker_events(sensor, c_on, c_off, spec.duration_s, rng)
        extra_x.append(fx)
        extra_y.append(fy)
        extra_t.append(ft)
        extra_p.append(fp)

    x = np.concatenate(chunks_x + [noise_x] + hot_x + extra_x).astype(np.uint16)
    y = np.concatenate(chunks_y + [noise_y] + hot_y + extra_y).astype(np.uint16)
    t = np.concatenate(chunks_t + [noise_t] + hot_t + extra_t)
    p = np.concatenate(chunks_p + [noise_p] + hot_p + extra_p).astype(np.int8)
    if sensor.jitter_s > 0:
        t = np.clip(t + rng.normal(0, sensor.jitter_s, t.size), 0, spec.duration_s)
    if sensor.max_rate_eps > 0:
        # A readout of at most max_rate events per second: each event leaves when it has
        # happened and the one before it has left (t_out[k] = max(t[k], t_out[k-1] + 1/R)).
        order = np.argsort(t, kind='stable')
        x, y, t, p = x[order], y[order], t[order], p[order]
        k = np.arange(t.size) / sensor.max_rate_eps
        t = np.maximum.accumulate(t - k) + k
    # Sensor clock.
    ticks = np.floor(t / sensor.clock_s).astype(np.int64)
    order = np.argsort(ticks, kind='stable')
    t_ns = spec.t0_ns + (ticks[order] * int(round(sensor.clock_s * 1e9)))
    events = EventBatch.from_arrays(x[order], y[order], t_ns, p[order], width=W, height=H,
                                    t0_ns=spec.t0_ns)
    if progress is not None:
        progress(1.0)
    return SimulationResult(events=events, spec=spec, trajectory=traj, renders=int(times.size))
