"""The window drawing keeps one size per sensor, and an affordable one on large sensors."""

import numpy as np
import pytest

from ibec3_ros.draw import display_scale, draw_window
from ibec3_ros.core.views import Coverage


@pytest.mark.parametrize('shape, out', [((260, 346), (520, 692)), ((320, 320), (640, 640)),
                                        ((480, 640), (480, 640)), ((720, 1280), (360, 640))])
def test_every_window_of_a_sensor_draws_at_one_size(shape, out):
    h, w = shape
    rng = np.random.default_rng(0)
    coverage = Coverage(0.5, 0.2, 0.1, 0.0, 3, False, 'more')
    corners = np.stack(np.meshgrid(np.linspace(0.2, 0.6, 8) * w, np.linspace(0.2, 0.6, 6) * h),
                       -1).reshape(-1, 2)
    drawn = [draw_window(iwe, shape=shape, corners=c, cols=8, rows=6,
                         velocity_px_s=v, window_s=0.1, reason=r, coverage=cov)
             for iwe, c, v, r, cov in [
                 (None, None, None, 'too_few_events', None),
                 (rng.normal(0, 1, shape).astype(np.float32), corners, np.array([300.0, 50.0]),
                  None, coverage)]]
    assert all(d.shape == (*out, 3) and d.dtype == np.uint8 for d in drawn)
    assert drawn[1].std() > drawn[0].std()          # something was drawn
    assert h * w * 3 * display_scale(w) ** 2 <= 1.3e6   # at most ~1.2 MB a message


def test_a_partial_frame_view_is_drawn_as_its_block():
    """A frame camera's partial (ChArUco) view, NaN outside its block: the block's corners
    drawn, none of the NaN ones (the node's ~/<name>/detections)."""
    from ibec3_ros.draw import draw_corners
    corners = np.full((4, 6, 2), np.nan)
    j, i = np.mgrid[1:4, 2:6]
    corners[1:4, 2:6] = np.stack([20 + 10 * i, 20 + 10 * j], axis=-1)
    img = np.zeros((80, 100, 3), np.uint8)
    pts = draw_corners(img, corners.reshape(-1, 2), 6, 4)
    assert pts.shape == (12, 2) and np.isfinite(pts).all()
    assert img[50, 60].any() and not img[5, 5].any()     # at corner (4, 3), not far off
