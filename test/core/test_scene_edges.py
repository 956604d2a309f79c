"""A board waved past the edges of the image: windows where part of it is outside are
rejected by name, and no kept view has a corner outside the image."""

from dataclasses import replace

import numpy as np

from ibec3_ros.config import Ibec3Config
from ibec3_ros.core import CalibrationSession, iter_windows
from ibec3_ros.sim import preset, simulate


def test_a_board_leaving_the_image():
    spec = preset('davis346_paper', duration_s=3.0, seed=4)
    spec = replace(spec, motion=replace(spec.motion, sweep=1.5, distance_m=(0.3, 0.45)))
    sim = simulate(spec)
    cam = sim.camera
    # The simulated board does leave the image: some corners of some poses are outside.
    outside = 0
    for t in np.linspace(0, 3.0, 31):
        pts = sim.trajectory.outline_points(t)
        outside += int(not pts.size or np.any((pts[:, 0] < 0) | (pts[:, 0] >= cam.width)
                                              | (pts[:, 1] < 0) | (pts[:, 1] >= cam.height)))
    assert outside >= 5
    cfg = Ibec3Config()
    session = CalibrationSession(cfg, cam.width, cam.height)
    results = [session.process(w) for w in
               iter_windows(sim.events, window_s=cfg.window_s, overlap=cfg.window_overlap)]
    assert session.stats.windows_processed == len(results) > 20
    assert sum(session.stats.rejections.values()) + session.stats.windows_accepted == len(results)
    assert session.stats.windows_accepted >= 3     # the poses inside still count
    for view in session.views.views:
        c = view.corners
        assert np.all((c >= 0) & (c < [cam.width, cam.height]))
