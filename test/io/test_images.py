"""sensor_msgs/Image pixels to grey frames, against a plain per-pixel reference."""

import numpy as np
from hypothesis import given, settings, strategies as st

from ibec3_ros.io.bag import grey_image

ENCODINGS = {'mono8': (1, 1), '8UC1': (1, 1), 'mono16': (1, 2), '16UC1': (1, 2),
             'rgb8': (3, 1), 'bgr8': (3, 1), 'rgba8': (4, 1), 'bgra8': (4, 1), '8UC3': (3, 1)}


def reference(encoding, height, width, step, bigendian, data):
    channels, depth = ENCODINGS[encoding]
    out = np.zeros((height, width), np.uint8)
    for r in range(height):
        for c in range(width):
            at = r * step + c * channels * depth
            if depth == 2:
                hi, lo = (data[at], data[at + 1]) if bigendian else (data[at + 1], data[at])
                out[r, c] = hi     # the top 8 bits of the 16
            elif channels == 1:
                out[r, c] = data[at]
            else:
                px = [int(v) for v in data[at:at + 3]]
                red, green, blue = px if encoding.startswith('rgb') else px[::-1]
                out[r, c] = min(255, int(0.299 * red + 0.587 * green + 0.114 * blue + 0.5))
    return out


@settings(max_examples=120, deadline=None)
@given(encoding=st.sampled_from(sorted(ENCODINGS)), height=st.integers(1, 6),
       width=st.integers(1, 7), pad=st.integers(0, 5), bigendian=st.booleans(),
       seed=st.integers(0, 2**32 - 1), short=st.booleans())
def test_grey_image_matches_the_reference(encoding, height, width, pad, bigendian, seed,
                                          short):
    channels, depth = ENCODINGS[encoding]
    step = width * channels * depth + pad
    data = np.random.default_rng(seed).integers(0, 256, step * height, dtype=np.uint8)
    if short:   # a buffer shorter than its header says
        assert grey_image(encoding, height, width, step, bigendian, data[:-1]) is None
        return
    got = grey_image(encoding, height, width, step, bigendian, data)
    want = reference(encoding, height, width, step, bigendian, data)
    # Colour weights in float32 against float64: one grey level at a .5 boundary.
    assert got.shape == (height, width) and got.dtype == np.uint8
    assert np.max(np.abs(got.astype(int) - want)) <= (1 if channels >= 3 else 0)


def test_unsupported_encodings_and_short_steps_are_refused():
    data = np.zeros(100, np.uint8)
    assert grey_image('bayer_rggb8', 4, 4, 4, False, data) is None
    assert grey_image('32FC1', 2, 2, 8, False, data) is None
    assert grey_image('rgb8', 2, 4, 11, False, data) is None      # step < width * 3
