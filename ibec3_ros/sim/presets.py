"""Named simulations (:data:`PRESETS`), scenes that suit any camera (:func:`camera_scene`)
and published calibrations of real cameras to simulate (:func:`load_lenses`)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..core.camera import CameraModel
from ..errors import ArgumentError
from .motion import MotionSpec
from .scene import BoardSpec, passers_by
from .sensor import SENSOR_PRESETS
from .simulate import SimulationSpec

__all__ = ['PRESETS', 'preset', 'camera_scene', 'PublishedLens', 'load_lenses']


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
        raise ArgumentError(f'unknown simulation preset {name!r}; choose one of {sorted(PRESETS)}')
    return _with_sensor(spec, sensor, overrides)


def _with_sensor(spec: SimulationSpec, sensor: str | None, overrides: dict) -> SimulationSpec:
    """``spec`` with ``overrides``, and with the sensor behaviour ``sensor`` (a
    :data:`SENSOR_PRESETS` name, or None to keep the spec's own)."""
    if sensor is not None:
        if sensor not in SENSOR_PRESETS:
            raise ArgumentError(f'unknown sensor preset {sensor!r}; choose one of '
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
    u0, u1, _, _ = board.pattern_box_m
    width_m = (board.cols + 1) * board.square_size_m if board.aprilgrid is None else u1 - u0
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
    raise ArgumentError(f'lens {entry.get("name")!r}: unknown model {entry["model"]!r}')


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
