"""A board waved past the edges of the image: windows where part of it is outside are
rejected by name, or with partial boards give views of the part inside; no kept view has
a corner outside the image."""

from dataclasses import replace

import numpy as np

from ibec3_ros.config import Ibec3Config
from ibec3_ros.core import CalibrationSession, iter_windows
from ibec3_ros.core.corners import seen
from ibec3_ros.core.rig import board_numberings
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
    assert session.stats.partial_windows == session.views.partial_views == 0
    # With partial boards, windows where part of the board is outside give views of the
    # part inside (its corners inside the image too), and nothing else changes.
    partial = CalibrationSession(cfg.updated(partial_boards=True), cam.width, cam.height)
    again = [partial.process(w) for w in
             iter_windows(sim.events, window_s=cfg.window_s, overlap=cfg.window_overlap)]
    assert partial.stats.partial_windows >= 3 and partial.views.partial_views >= 1
    assert partial.stats.windows_accepted > session.stats.windows_accepted
    for first, second in zip(results, again):
        if first.accepted:
            assert np.array_equal(first.detection.corners, second.detection.corners)
    for view in partial.views.views:
        c = view.corners[seen(view.corners)]
        assert len(c) >= 12 and np.all((c >= 0) & (c < [cam.width, cam.height]))
    # Blocks placed by the track from the window before carry their corners' true IDs:
    # each corner is the true corner of its ID, in one of the board's own numberings
    # (the detector numbers a whole board so too, up to its half turn).
    numberings = board_numberings(spec.board.cols, spec.board.rows)
    placed = [r for r in again if r.accepted and r.detection.partial and r.detection.placed]
    assert partial.stats.partial_placed == len(placed) >= 2
    for r in placed + [r for r in again if r.accepted and not r.detection.partial]:
        mask = seen(r.detection.corners)
        truth = sim.trajectory.project_corners((r.t_ref_ns - spec.t0_ns) * 1e-9)
        ids = np.flatnonzero(mask)
        distance = np.hypot(*(r.detection.corners[mask][:, None] - truth[None]).transpose(2, 0, 1))
        # Near the true corners (here 0.1-0.7 px median; a neighbour is a spacing, 14-22
        # px, away), each the one of its ID.
        assert np.median(distance.min(axis=1)) < 0.1 * r.detection.spacing_px
        assert any(np.array_equal(p[ids], distance.argmin(axis=1)) for p in numberings)
    # A partial view's block is refined as a board of its own (the true lens's rectifier
    # here), and keeps its unseen corners unseen.
    from ibec3_ros.core.camera import Rectifier
    from ibec3_ros.core.pipeline import _refine_one
    rectifier = Rectifier.from_camera(cam)
    refined = [(view, _refine_one((view, rectifier, partial.config)))
               for view in partial.views.views if not seen(view.corners).all()]
    refined = [(view, r) for view, r in refined if r is not None]
    assert refined
    before, after = [], []
    for view, corners in refined:
        assert np.array_equal(seen(corners), seen(view.corners))
        mask = seen(corners)
        truth = sim.trajectory.project_corners((view.t_ref_ns - spec.t0_ns) * 1e-9)
        for points, errors in ((view.corners[mask], before), (corners[mask], after)):
            distance = np.hypot(*(points[:, None] - truth[None]).transpose(2, 0, 1))
            errors.append(float(np.mean(distance.min(axis=1))))
    # Each block's corners near the true ones (here 0.17-0.31 px), nearer than before
    # on the whole (0.13-0.79 px).
    assert max(after) < 0.4 and np.mean(after) < np.mean(before)
