"""The scene of a simulated recording: a printed checkerboard on a card, the hand that
holds it, and people walking past far behind it."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..core.camera import CameraModel
from ..core.markers import AprilGridSpec, CharucoSpec, aprilgrid_lattice, aprilgrid_points

__all__ = ['BoardSpec', 'PasserBy', 'passers_by', 'board_object_points']


@dataclass(frozen=True, repr=False)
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
    marker_size_m : float
        Side of the ArUco markers in the white squares, metres: a ChArUco board
        (OpenCV's layout, :mod:`ibec3_ros.core.markers`); 0 for a plain checkerboard.
    aruco_dictionary : str
        The markers' dictionary (:func:`ibec3_ros.core.markers.aruco_dictionary`).
    charuco_legacy : bool
        A ChArUco board in OpenCV's layout before 4.6 (:class:`CharucoSpec`'s ``legacy``).
    tag_spacing : float
        An AprilGrid (Kalibr's, :class:`~ibec3_ros.core.markers.AprilGridSpec`) of cols x
        rows tags of side ``square_size_m``, this share of it apart; 0 for a board of
        squares. Rendered on a grid of the tags' bits, so the spacing must be a whole
        number of bits (0.3, 0.2, ...). Seen upright (y up) from the camera at the
        identity pose, as Kalibr prints it.
    """

    cols: int = 8
    rows: int = 6
    square_size_m: float = 0.03
    margin_m: float = 0.025
    black: float = 0.12
    white: float = 0.80
    hand: bool = False
    marker_size_m: float = 0.0
    aruco_dictionary: str = '4x4_50'
    charuco_legacy: bool = False
    tag_spacing: float = 0.0

    def __post_init__(self):
        grid = self.aprilgrid
        if grid is not None and abs(self.tag_spacing * grid.bits
                                    - round(self.tag_spacing * grid.bits)) > 1e-9:
            raise ValueError(f'tag_spacing {self.tag_spacing}: the simulator renders '
                             f'spacings of whole bits (1/{grid.bits} of a tag)')

    def __repr__(self) -> str:
        # A checkerboard reads as before marker boards existed: simulations cached by
        # their spec's repr (the benches') stay valid.
        skip = {'tag_spacing'} if self.aprilgrid is None else set()
        if self.charuco is None:
            skip |= {'marker_size_m', 'aruco_dictionary'}
        if not self.charuco_legacy:
            skip.add('charuco_legacy')
        return 'BoardSpec(' + ', '.join(f'{f.name}={getattr(self, f.name)!r}' for f in fields(self)
                                        if f.name not in skip) + ')'

    @property
    def aprilgrid(self) -> AprilGridSpec | None:
        """The board as an AprilGrid, or None."""
        if self.tag_spacing <= 0:
            return None
        return AprilGridSpec(self.cols, self.rows, self.square_size_m, self.tag_spacing)

    @property
    def config_params(self) -> dict:
        """The board as :class:`~ibec3_ros.config.Ibec3Config` parameters (the ones that
        differ from a checkerboard's left out for one)."""
        params = dict(board_cols=self.cols, board_rows=self.rows,
                      square_size_m=self.square_size_m)
        if self.charuco is not None:
            params.update(board_type='charuco', marker_size_m=self.marker_size_m,
                          aruco_dictionary=self.aruco_dictionary)
            if self.charuco_legacy:
                params['charuco_legacy'] = True
        if self.aprilgrid is not None:
            params.update(board_type='aprilgrid', tag_spacing=self.tag_spacing)
        return params

    @property
    def corner_grid(self) -> tuple[int, int]:
        """(cols, rows) of the board's corners: inner corners of squares, or an
        AprilGrid's tags' corners."""
        grid = self.aprilgrid
        return (self.cols, self.rows) if grid is None else (grid.corner_cols, grid.corner_rows)

    @property
    def pattern_box_m(self) -> tuple[float, float, float, float]:
        """(u0, u1, v0, v1) of the printed pattern in board coordinates, metres (the
        card adds ``margin_m`` around it)."""
        s = self.square_size_m
        grid = self.aprilgrid
        if grid is None:
            return -s, self.cols * s, -s, self.rows * s
        gap = s * self.tag_spacing
        lattice = aprilgrid_lattice(grid) * s
        return (-gap, float(lattice[..., 0].max()) + gap, -gap,
                float(lattice[..., 1].max()) + gap)

    @property
    def charuco(self) -> CharucoSpec | None:
        """The board as a ChArUco board, or None for a plain checkerboard."""
        if self.marker_size_m <= 0:
            return None
        return CharucoSpec(self.cols, self.rows, self.square_size_m, self.marker_size_m,
                           self.aruco_dictionary, self.charuco_legacy)


_SKIN = 0.45
_ARM_M = 0.15          # how far palm and arm reach out of the card, metres


def _hand_boxes(board: BoardSpec) -> list[tuple[float, float, float, float]]:
    """(u0, u1, v0, v1) boxes of the thumb and of palm and arm, board coordinates."""
    s, m = board.square_size_m, board.margin_m
    u0, _, v0, v1 = board.pattern_box_m
    edge = u0 - m
    middle = 0.5 * (v0 + v1)
    return [(edge - 0.005, edge + m + 0.6 * s, middle - 0.011, middle + 0.011),
            (edge - _ARM_M, edge, middle - 0.045, middle + 0.045)]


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


def board_object_points(board: BoardSpec) -> np.ndarray:
    """Corners of the board in the simulator's board frame, by ID, metres.

    Returns
    -------
    (K, 3) float64 ndarray
        (i * square, j * square, 0) for row j, column i of a board of squares; an
        AprilGrid's corners in Kalibr's order, its y axis (up the print) along -v.
    """
    grid = board.aprilgrid
    if grid is not None:
        pts = aprilgrid_points(grid).astype(np.float64)
        pts[:, 1] = pts[:, 1].max() - pts[:, 1]
        return pts
    j, i = np.mgrid[0:board.rows, 0:board.cols]
    pts = np.zeros((board.rows * board.cols, 3))
    pts[:, 0] = i.ravel() * board.square_size_m
    pts[:, 1] = j.ravel() * board.square_size_m
    return pts
