"""Warping events and the Image of Warped Events, IWE (IBEC3 eqs. 4-5).

Events are moved along one image-plane velocity to a reference time (eq. 4) and
voted into a 2-D histogram with bilinear weights (eq. 5). Voting is one pass of a
compiled kernel (:mod:`~ibec3_ros.core.kernels`), or without it one ``np.bincount``
over the four neighbour pixels of every event; never a Python loop over events nor
``np.add.at`` (about 10x slower than the bincount).

Which IWE is used where, and why the signed one:

- Motion fit: the polarity-weighted (signed) IWE of eq. 5, lightly smoothed (sigma 1 px)
  inside the objective. Leading and trailing edges of a moving square carry opposite
  polarity, so both sharpen at the true velocity, and uncorrelated noise partly cancels.
- Corners: the signed IWE too, smoothed with sigma 1 px. At the true motion it
  approximates the derivative of the board's brightness along the motion, so around an
  inner corner it is point-antisymmetric: each edge line changes polarity where it
  crosses the other. That makes the crossing a strong Shi-Tomasi feature even when the
  edge nearly parallel to the motion is faint, and it is what the sub-pixel refinement
  of :mod:`ibec3_ros.core.corners` solves for (the systematic lag of OFF against ON
  events cancels in it). The absolute IWE has neither property: its crossings are weak
  "+" shapes, and its blob at the junction is pulled towards the stronger edge.
- Both weigh ON and OFF events so that each polarity has the same total weight
  (:func:`balanced_polarity`): a real sensor's ON and OFF thresholds differ.
"""

from __future__ import annotations

import cv2
import numpy as np

from .kernels import kernels

__all__ = ['warp_events', 'balanced_polarity', 'BilinearVotes', 'accumulate', 'compute_iwe',
           'normalize_to_uint8']


def balanced_polarity(p: np.ndarray) -> np.ndarray:
    """Signed vote weights that give ON and OFF events equal total weight.

    An event stands for one contrast threshold of log-intensity change, and a sensor's
    ON and OFF thresholds differ (a DAVIS346: about 0.3 against 0.2, so 37 % of its events
    are ON). A board that passes over the pixels raises and lowers their log intensity by
    the same total, so the count ratio of the two polarities is the inverse of their
    thresholds' ratio: weighting each polarity by the other's count restores the
    brightness derivative the signed IWE stands for (eq. 5 assumes equal thresholds).
    Without it the stronger polarity's edges dominate, the corners lose their
    point antisymmetry, and with a fast photoreceptor most lattices are lost.

    Parameters
    ----------
    p : (N,) ndarray
        Polarities (+1 ON, -1 OFF).

    Returns
    -------
    (N,) float32 ndarray
        +N / (2 N_on) for ON events, -N / (2 N_off) for OFF events (mean magnitude 1);
        plain +-1 when either polarity is absent.
    """
    p = np.asarray(p)
    on = p > 0
    n_on = int(np.count_nonzero(on))
    n_off = p.size - n_on
    if n_on == 0 or n_off == 0:
        return np.where(on, np.float32(1), np.float32(-1))
    return np.where(on, np.float32(p.size / (2 * n_on)), np.float32(-p.size / (2 * n_off)))


def warp_events(
    x: np.ndarray, y: np.ndarray, dt_s: np.ndarray, velocity_px_s: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Move events to the reference time along one velocity (eq. 4).

    Parameters
    ----------
    x, y : (N,) ndarray
        Event pixel coordinates.
    dt_s : (N,) float ndarray
        ``t_ref - t`` for every event, in seconds.
    velocity_px_s : (2,) array_like
        Image-plane velocity (vx, vy) in pixels per second.

    Returns
    -------
    xw, yw : (N,) float32 ndarray
        Warped coordinates in pixels.
    """
    vx, vy = float(velocity_px_s[0]), float(velocity_px_s[1])
    dt = dt_s.astype(np.float32, copy=False)
    xw = x.astype(np.float32) + np.float32(vx) * dt
    yw = y.astype(np.float32) + np.float32(vy) * dt
    return xw, yw


class BilinearVotes:
    """Bilinear votes of warped events into an image, and the pull-back of image gradients.

    The image has a one-pixel border on every side, so events warped just outside the
    sensor still vote (and still receive gradient); events further out are dropped.
    The compiled kernels (:mod:`~ibec3_ros.core.kernels`) do this in one pass per call;
    without them, one ``np.bincount`` over the four neighbours of every event.

    Parameters
    ----------
    xw, yw : (N,) float ndarray
        Warped event coordinates in pixels.
    weights : (N,) float ndarray or None
        Vote weight per event (polarity for eq. 5); None votes 1 per event.
    shape : (int, int)
        (height, width) of the sensor.
    """

    def __init__(self, xw: np.ndarray, yw: np.ndarray, weights: np.ndarray | None,
                 shape: tuple[int, int]) -> None:
        height, width = shape
        self.shape = (int(height), int(width))
        self.padded_shape = (height + 2, width + 2)
        self._kernels = kernels()
        if self._kernels is not None:
            self.xw = np.ascontiguousarray(xw, np.float32)
            self.yw = np.ascontiguousarray(yw, np.float32)
            self.weights = None if weights is None else np.ascontiguousarray(weights,
                                                                             np.float32)
            return
        xp = xw + np.float32(1.0)
        yp = yw + np.float32(1.0)
        inside = (xp >= 0) & (xp < width + 1) & (yp >= 0) & (yp < height + 1)
        if not inside.all():
            xp = np.where(inside, xp, 0)
            yp = np.where(inside, yp, 0)
        # Indices as intp: np.bincount converts anything narrower first, which costs
        # more than the count itself.
        ix = xp.astype(np.intp)
        iy = yp.astype(np.intp)
        self.a = (xp - ix).astype(np.float32)
        self.b = (yp - iy).astype(np.float32)
        w = np.ones(xw.shape, np.float32) if weights is None else weights.astype(np.float32)
        if not inside.all():
            w = np.where(inside, w, 0).astype(np.float32)
        self.w = w
        self.stride = width + 2
        self.i00 = iy * self.stride + ix

    def image(self) -> np.ndarray:
        """Return the padded vote image, shape (height + 2, width + 2), float64."""
        if self._kernels is not None:
            return self._kernels.votes(self.xw, self.yw, self.weights, *self.shape)
        a, b, w = self.a, self.b, self.w
        wb = w * b
        wnb = w - wb
        offsets = np.array([0, 1, self.stride, self.stride + 1], dtype=np.intp)[:, None]
        idx = (self.i00[None, :] + offsets).ravel()
        # float64 weights: np.bincount converts float32 ones at several times the cost.
        vals = np.empty((4, a.shape[0]), dtype=np.float64)
        np.multiply(wnb, a, out=vals[1])
        np.subtract(wnb, vals[1], out=vals[0])
        np.multiply(wb, a, out=vals[3])
        np.subtract(wb, vals[3], out=vals[2])
        vals = vals.ravel()
        size = self.padded_shape[0] * self.padded_shape[1]
        return np.bincount(idx, weights=vals, minlength=size).reshape(self.padded_shape)

    def pullback(self, grad_image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Chain an image gradient back to the warped coordinates.

        Parameters
        ----------
        grad_image : (height + 2, width + 2) ndarray
            dF/dI for a scalar F of the padded image.

        Returns
        -------
        gx, gy : (N,) float32 ndarray
            dF/dxw and dF/dyw per event.
        """
        if self._kernels is not None:
            return self._kernels.pullback(self.xw, self.yw, self.weights,
                                          np.ascontiguousarray(grad_image, np.float32))
        g = grad_image.astype(np.float32, copy=False).ravel()
        g00 = g[self.i00]
        g10 = g[self.i00 + 1]
        g01 = g[self.i00 + self.stride]
        g11 = g[self.i00 + self.stride + 1]
        a, b = self.a, self.b
        gx = self.w * ((g10 - g00) + b * ((g11 - g01) - (g10 - g00)))
        gy = self.w * ((g01 - g00) + a * ((g11 - g10) - (g01 - g00)))
        return gx, gy


def accumulate(xw: np.ndarray, yw: np.ndarray, weights: np.ndarray | None,
               shape: tuple[int, int]) -> np.ndarray:
    """Bilinear voting of warped events into an image of the sensor's shape.

    Returns
    -------
    (height, width) float64 ndarray
    """
    padded = BilinearVotes(xw, yw, weights, shape).image()
    return padded[1:-1, 1:-1]


def compute_iwe(
    x: np.ndarray,
    y: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    *,
    velocity_px_s: np.ndarray,
    t_ref: float,
    shape: tuple[int, int],
    signed: bool = True,
    sigma_px: float = 0.0,
) -> np.ndarray:
    """Image of Warped Events of one window (eqs. 4-5).

    Parameters
    ----------
    x, y, t, p : (N,) ndarray
        Event columns, rows, times (s) and polarities (+1/-1, or signed weights such as
        :func:`balanced_polarity`'s).
    velocity_px_s : (2,) array_like
        Image-plane velocity in pixels per second.
    t_ref : float
        Reference time in seconds, same base as ``t``.
    shape : (int, int)
        (height, width) of the sensor.
    signed : bool
        Weight votes by polarity (eq. 5); otherwise count events.
    sigma_px : float
        Standard deviation of an optional Gaussian smoothing, in pixels.

    Returns
    -------
    (height, width) float32 ndarray
        Sum of polarity (or count) per pixel.
    """
    xw, yw = warp_events(x, y, t_ref - t, np.asarray(velocity_px_s, dtype=float))
    image = accumulate(xw, yw, p if signed else None, shape).astype(np.float32)
    if sigma_px > 0:
        image = cv2.GaussianBlur(image, (0, 0), sigma_px)
    return image


def normalize_to_uint8(image: np.ndarray, *, percentile: float = 99.5) -> np.ndarray:
    """Map an IWE to mono8 for display: zero to mid-grey for a signed image, robust scale.

    Parameters
    ----------
    image : (H, W) ndarray
        Signed or non-negative IWE.
    percentile : float
        Percentile of ``|image|`` mapped to full scale.
    """
    # The percentile of every 4th pixel in each direction: a display scale does not need
    # more, and a full-image percentile costs more than the rest of the window's display.
    magnitude = np.abs(image[::4, ::4])
    scale = float(np.percentile(magnitude, percentile)) if magnitude.size else 0.0
    if scale <= 0:
        scale = float(np.abs(image).max()) or 1.0
    if image.min() < 0:
        out = 127.5 + 127.5 * np.clip(image / scale, -1.0, 1.0)
    else:
        out = 255.0 * np.clip(image / scale, 0.0, 1.0)
    return out.astype(np.uint8)
