"""Camera models against OpenCV, the ray error metric, and the simulator."""

from dataclasses import replace

import cv2
import numpy as np
import pytest

from ibec3_ros import sim as S
from ibec3_ros.core.camera import CameraModel, ray_error
from ibec3_ros.core.quality import measure_quality

CAMERAS = [S.PRESETS[name].camera for name in sorted(S.PRESETS)]


@pytest.mark.parametrize('cam', CAMERAS, ids=[c.model for c in CAMERAS])
def test_projection_matches_opencv_and_undistortion_inverts_it(cam):
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.6, -0.45, 1], [0.6, 0.45, 1], (500, 3))
    uv = cam.project(pts)
    if cam.model == 'equidistant':
        ref, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                           cam.K, cam.D)
    else:
        ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.K, cam.D)
    np.testing.assert_allclose(uv, ref.reshape(-1, 2), atol=1e-9)
    xn, yn = cam.undistort_normalized(uv[:, 0], uv[:, 1])
    np.testing.assert_allclose(np.stack([xn, yn], 1), pts[:, :2], atol=1e-9)


def test_a_pickled_camera_leaves_its_cache_behind_and_rebuilds_the_same():
    import pickle
    cam = CameraModel(CAMERAS[0].width, CAMERAS[0].height, CAMERAS[0].K, CAMERAS[0].D,
                      CAMERAS[0].model)
    rays, mask = cam.pixel_rays(), cam.valid_mask(1)
    sent = pickle.dumps(cam)
    assert len(sent) < rays.nbytes / 100       # what a worker process is sent
    back = pickle.loads(sent)
    assert back._cache == {} and cam._cache     # the sender keeps its own
    np.testing.assert_array_equal(back.K, cam.K)
    np.testing.assert_array_equal(back.D, cam.D)
    assert back.model == cam.model and back.size == cam.size
    np.testing.assert_array_equal(back.pixel_rays(), rays)
    np.testing.assert_array_equal(back.valid_mask(1), mask)


def test_ray_error_is_zero_for_the_truth_and_grows_with_focal_error():
    cam = CAMERAS[0]
    # Identical rays: what is left is the rounding of the best rotation (about 1e-16 rad
    # times the focal length), on any CPU; arccos of the dot product gave up to 1e-5 px.
    assert ray_error(cam, cam, step_px=4).mean_px < 1e-9
    small = ray_error(cam, cam.with_K(cam.K * [[1.002], [1.002], [1]]), step_px=4)
    large = ray_error(cam, cam.with_K(cam.K * [[1.01], [1.01], [1]]), step_px=4)
    assert 0 < small.mean_px < large.mean_px
    shifted = ray_error(cam, cam.with_K(cam.K + [[0, 0, 2], [0, 0, 0], [0, 0, 0]]), step_px=4)
    assert shifted.principal_point_error_px == pytest.approx(2.0)
    assert shifted.mean_px < 0.5  # mostly absorbed by a rotation
    # That rotation turns the estimate's rays onto the true ones: +2 px in cx moves every
    # ray's x the other way, a turn about the y axis by about 2 / fx rad.
    R = shifted.rotation
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.degrees(np.arccos((np.trace(R) - 1) / 2)) == pytest.approx(
        shifted.rotation_deg, abs=1e-9)
    axis_angle = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2
    assert axis_angle[1] == pytest.approx(2.0 / cam.fx, rel=0.2)
    assert abs(axis_angle[0]) < 0.1 * abs(axis_angle[1])
    uv = np.array([[30.0, 40.0], [300.0, 200.0]])
    true_rays = cam.pixel_rays(uv[:, 0], uv[:, 1]).reshape(-1, 3)
    estimated = cam.with_K(cam.K + [[0, 0, 2], [0, 0, 0], [0, 0, 0]])
    turned = estimated.pixel_rays(uv[:, 0], uv[:, 1]).reshape(-1, 3) @ R.T
    assert np.max(np.abs(turned - true_rays)) < np.max(np.abs(
        estimated.pixel_rays(uv[:, 0], uv[:, 1]).reshape(-1, 3) - true_rays))


def test_simulator_is_deterministic_and_realistic():
    spec = S.preset('davis346_paper', duration_s=0.4, seed=11)
    a = S.simulate(spec).events
    b = S.simulate(spec).events
    assert len(a) == len(b) and np.array_equal(a.x, b.x) and np.array_equal(a.t, b.t)
    assert np.all(np.diff(a.t) >= 0)
    assert a.x.max() < 346 and a.y.max() < 260
    assert set(np.unique(a.p)) == {-1, 1}
    ticks = a.t * 1e6
    assert np.allclose(ticks, np.round(ticks), atol=1e-3)  # 1 us clock
    other = S.simulate(S.preset('davis346_paper', duration_s=0.4, seed=12)).events
    assert len(other) != len(a)


def test_progress_rises_to_one(monkeypatch):
    import importlib
    simulate_module = importlib.import_module('ibec3_ros.sim.simulate')  # not the function
    every = 100
    monkeypatch.setattr(simulate_module, 'PROGRESS_EVERY_RENDERS', every)
    done = []
    result = S.simulate(S.preset('davis346_paper', duration_s=0.4, seed=11),
                        progress=done.append)
    # Every 100 renders (a step with nothing to render reports none), rising, 1 at the end.
    assert 3 <= len(done) <= result.renders // every + 1 and done[-1] == 1.0, done
    assert all(b > a for a, b in zip(done, done[1:])), done


def test_sharp_iwe_has_narrow_lines_and_noise_does_not_matter_to_the_measure():
    img = np.zeros((100, 100), np.float32)
    img[:, 50] = 10
    sharp = measure_quality(img)
    wide = measure_quality(cv2.GaussianBlur(img, (0, 0), 4))
    assert sharp.edge_width_px < 4 < wide.edge_width_px
    assert measure_quality(img * 7).edge_width_px == pytest.approx(sharp.edge_width_px)


def test_sensor_presets_reproduce_a_real_davis346():
    """indoor: ON thresholds above OFF ones give the real DAVIS346 recording's 37 % ON
    events; ideal stays symmetric."""
    from ibec3_ros.sim import preset, simulate
    shares = {}
    for sensor in ('ideal', 'indoor'):
        events = simulate(preset('davis346_paper', sensor=sensor, duration_s=0.6, seed=4)).events
        shares[sensor] = float(np.mean(events.p > 0))
        assert np.all(np.diff(events.t) >= 0)
    assert 0.45 < shares['ideal'] < 0.55
    assert 0.31 < shares['indoor'] < 0.43
    with pytest.raises(ValueError, match='sensor preset'):
        preset('davis346_paper', sensor='bright')


def test_photoreceptor_lag_grows_in_the_dark():
    """A board gliding at constant speed: with the photoreceptor's low-pass, each pixel's
    events come later than an ideal pixel's, and later still in dim light."""
    from dataclasses import replace as dc_replace

    from ibec3_ros.sim import (SENSOR_PRESETS, LinearTrajectory, preset, rotation_matrix,
                               simulate)
    quiet = dict(noise_rate_hz=0.0, hot_pixels=0, refractory_s=0.0)

    def first_times(**sensor):
        spec = preset('davis346_paper', duration_s=0.25, seed=2)
        spec = dc_replace(spec, sensor=dc_replace(SENSOR_PRESETS['ideal'], **quiet, **sensor))
        traj = LinearTrajectory(spec, rotation_matrix(0.1, -0.1, 0.3),
                                np.array([-0.15, -0.08, 0.5]), np.array([0.25, 0.1, 0.0]))
        ev = simulate(spec, trajectory=traj).events
        first = np.full(346 * 260, np.inf)
        np.minimum.at(first, ev.y.astype(int) * 346 + ev.x, ev.t)
        return first
    ideal = first_times()
    indoor = first_times(photoreceptor_hz=300.0, illumination=1.0)
    dim = first_times(photoreceptor_hz=300.0, illumination=0.15)
    both = np.isfinite(ideal) & np.isfinite(indoor) & np.isfinite(dim)
    lag_indoor = np.median(indoor[both] - ideal[both])
    lag_dim = np.median(dim[both] - ideal[both])
    assert 0.0 < lag_indoor < lag_dim < 0.05, (lag_indoor, lag_dim)


def test_readout_limit_and_jitter():
    from dataclasses import replace as dc_replace

    from ibec3_ros.sim import SENSOR_PRESETS, preset, simulate
    spec = preset('davis346_paper', duration_s=0.3, seed=5)
    limited = dc_replace(spec, sensor=dc_replace(SENSOR_PRESETS['ideal'], max_rate_eps=2e6,
                                                 jitter_s=1e-4))
    ev = simulate(limited).events
    assert np.all(np.diff(ev.t) >= 0)
    # No millisecond holds more than the readout lets through (plus one clock tick).
    per_ms = np.bincount((ev.t * 1e3).astype(int))
    assert per_ms.max() <= 2e6 * 1e-3 + 2


def test_a_hand_holds_the_board():
    """The indoor board is held: skin over the margin and some outer squares, an arm off
    the card, moving with it; inner corners away from the thumb stay as they were."""
    from dataclasses import replace as dc_replace

    from ibec3_ros.sim import Trajectory, preset, render_intensity
    held = preset('davis346_paper', sensor='indoor', duration_s=1.0, seed=1)
    assert held.board.hand
    bare = dc_replace(held, board=dc_replace(held.board, hand=False))
    traj = Trajectory(held, np.random.default_rng(1))
    R, T = traj.pose(0.7)
    a, b = render_intensity(held, R, T), render_intensity(bare, R, T)
    changed = np.abs(a - b) > 0.05
    assert 300 < changed.sum() < 0.25 * changed.size
    skin = np.isclose(a[changed], 0.45, atol=0.02).mean()
    assert skin > 0.5
    corners = traj.project_corners(0.7)
    far = corners[np.argsort(-np.hypot(*(corners - corners[0]).T))[:10]]
    inside = (far >= 0).all(1) & (far[:, 0] < 346) & (far[:, 1] < 260)
    xi, yi = far[inside].round().astype(int).T
    assert not changed[yi, xi].any()


def test_people_walk_past_behind_the_board():
    """busy: people pass behind the board, one every few seconds, their image speed and
    width set by the focal length; their events lie where they walk, both polarities
    (dark clothes arriving, then leaving), and the board's events are untouched
    elsewhere."""
    from dataclasses import replace as dc_replace

    from ibec3_ros.sim import PasserBy, preset, simulate
    busy = preset('davis346_paper', sensor='busy', duration_s=16.0, seed=3)
    assert len(busy.passers_by) == 3 and busy.sensor == preset(
        'davis346_paper', sensor='indoor').sensor
    assert all(0 <= p.enter_s < 16.0 for p in busy.passers_by)
    narrow = preset('davis346_narrow', sensor='busy', duration_s=16.0, seed=3)
    for a, b in zip(busy.passers_by, narrow.passers_by):  # same draws, another lens
        assert b.speed_px_s / a.speed_px_s == pytest.approx(415.0 / 292.0)
        assert b.width_px / a.width_px == pytest.approx(415.0 / 292.0)
        assert 50 < abs(a.speed_px_s) < 240 and 30 < a.width_px < 70
    assert preset('davis346_paper', sensor='indoor').passers_by == ()

    plain = preset('davis346_paper', duration_s=0.5, seed=6)
    person = PasserBy(enter_s=0.0, speed_px_s=160.0, width_px=40.0)
    walked = dc_replace(plain, passers_by=(person,))
    a, b = simulate(plain).events, simulate(walked).events
    count = np.zeros((2, 260, 346), int)
    for k, ev in enumerate((a, b)):
        np.add.at(count[k], (ev.y, ev.x), 1)
    extra = count[1] - count[0]
    ys, xs = np.nonzero(extra)
    # Swept: torso from x = -40 to 40 + 80, y from 36 % of the image; head above it.
    assert xs.max() <= 82 and ys.min() >= int(0.12 * 260) - 2, (xs.max(), ys.min())
    assert extra.sum() > 3000
    mine = (b.x <= 82) & (b.y >= 0.36 * 260) & (count[0][b.y, b.x] == 0)
    assert 0.3 < np.mean(b.p[mine] > 0) < 0.7


def test_the_board_hides_the_people_behind_it():
    from dataclasses import replace as dc_replace

    from ibec3_ros.sim import PasserBy, Trajectory, preset, render_intensity
    plain = preset('davis346_paper', duration_s=1.0, seed=6)
    traj = Trajectory(plain, np.random.default_rng(6))
    R, T = traj.pose(0.25)
    middle = traj.project_corners(0.25)[:, 0].mean()
    # Its torso spans middle - 40 .. middle + 40 at t = 0.25.
    person = PasserBy(enter_s=0.25 - (middle - 40 + 80) / 100.0, speed_px_s=100.0,
                      width_px=80.0)
    a = render_intensity(plain, R, T, t=0.25)
    b = render_intensity(dc_replace(plain, passers_by=(person,)), R, T, t=0.25)
    # The inner corners' hull lies a square inside the card's edge, all of it board.
    pattern = np.zeros(a.shape, np.uint8)
    hull = cv2.convexHull(traj.project_corners(0.25).astype(np.float32)).astype(np.int32)
    cv2.fillConvexPoly(pattern, hull, 1)
    inside = pattern > 0
    assert inside.sum() > 5000
    assert np.abs(a[inside] - b[inside]).max() < 1e-5  # float32 rounding of full cover
    card = np.abs(a - plain.sensor.background) > 1e-3
    behind = ~card & (np.abs(b - person.reflectance) < 1e-3)
    assert behind.sum() > 1000
    assert np.all(np.abs(np.nonzero(behind)[1] + 0.5 - middle) <= 41)


def test_a_person_the_colour_of_the_background_changes_no_event():
    """Rendering the people's rectangles leaves the board's pixels as the board's own
    rendering made them (each pixel is rendered once per step)."""
    from dataclasses import replace as dc_replace

    from ibec3_ros.sim import PasserBy, Trajectory, preset, simulate
    plain = preset('davis346_paper', duration_s=0.5, seed=6)
    middle = Trajectory(plain, np.random.default_rng(6)).project_corners(0.25)[:, 0].mean()
    # Over the board for most of the half second (its left side at `middle` at 0.25 s).
    invisible = PasserBy(enter_s=0.25 - (middle + 60) / 240.0, speed_px_s=240.0,
                         width_px=60.0, reflectance=plain.sensor.background)
    a = simulate(plain).events
    b = simulate(dc_replace(plain, passers_by=(invisible,))).events
    assert len(a) == len(b) and np.array_equal(a.x, b.x) and np.array_equal(a.t, b.t)


# The IBEC3 paper's own frame-based DAVIS346 calibration (k1 k2 p1 p2 k3): its fitted
# polynomial turns back in the outermost corners of the image.
FOLDING_LENS = CameraModel(346, 260, np.array([[291.95, 0, 163.41], [0, 292.73, 130.17],
                                               [0, 0, 1]]),
                           np.array([-0.427, 0.355, 0.000, 0.003, -0.233]), 'plumb_bob')


def test_ray_error_leaves_out_pixels_outside_the_region_and_without_a_true_ray():
    cam = CAMERAS[0]
    other = CameraModel(cam.width, cam.height, cam.K, cam.D * 1.05, cam.model)
    everywhere = ray_error(cam, other, step_px=2)
    centre = np.zeros((cam.height, cam.width), bool)
    centre[100:160, 140:200] = True
    inside = ray_error(cam, other, step_px=2, region=centre)
    assert inside.pixels == 30 * 30 and everywhere.pixels == 130 * 173
    assert inside.mean_px < 0.5 * everywhere.mean_px     # distortion errors grow outwards
    assert 0.99 < FOLDING_LENS.valid_fraction() < 0.995
    assert ray_error(FOLDING_LENS, FOLDING_LENS).pixels == int(FOLDING_LENS.valid_mask(1).sum())
    with pytest.raises(ValueError, match='region of shape'):
        ray_error(cam, other, region=centre[:, :10])


def test_a_folding_lens_sees_nothing_beyond_its_fold():
    rays = S.scene_rays(FOLDING_LENS)
    valid = FOLDING_LENS.valid_mask(step_px=1)
    assert np.all(np.isnan(rays[~valid])) and np.all(np.isfinite(rays[valid]))
    spec = S.camera_scene(FOLDING_LENS, duration_s=0.6, seed=2, fill=(0.6, 0.9),
                          motion=S.MotionSpec(sweep=1.0))
    events = S.simulate(spec).events
    folded = ~valid[events.y, events.x]
    # Only background activity and hot pixels fire there (0.2 Hz per pixel, 8 hot ones).
    assert folded.sum() < 0.01 * len(events)
    board = np.ones(len(events), bool)
    assert np.count_nonzero(board & ~folded) > 100_000


def test_camera_scene_sizes_the_board_to_the_image():
    for cam in (CAMERAS[0], FOLDING_LENS,
                CameraModel(1280, 720, np.array([[1050., 0, 640], [0, 1050, 360], [0, 0, 1]]),
                            np.zeros(4), 'equidistant')):
        spec = S.camera_scene(cam, fill=(0.3, 0.6))
        near, far = spec.motion.distance_m
        width_m = (spec.board.cols + 1) * spec.board.square_size_m
        pinhole = CameraModel(cam.width, cam.height, cam.K, np.zeros(5), 'plumb_bob')
        for distance, share in ((near, 0.6), (far, 0.3)):
            edges = pinhole.project(np.array([[-width_m / 2, 0, distance],
                                              [width_m / 2, 0, distance]]))
            assert (edges[1, 0] - edges[0, 0]) / cam.width == pytest.approx(share, rel=0.02)
    indoor = S.camera_scene(CAMERAS[0], sensor='indoor')
    assert indoor.board.hand and indoor.sensor == replace(
        S.SENSOR_PRESETS['indoor'], background=indoor.sensor.background)


def test_load_lenses_reads_each_kind_of_published_calibration(tmp_path):
    path = tmp_path / 'lenses.yaml'
    path.write_text("""
- {name: a, sensor: DAVIS346, width: 346, height: 260, model: radtan,
   K: [250, 251, 170, 130], dist: [-0.38, 0.15, 0.001, -0.002]}
- {name: b, sensor: Gen4, width: 1280, height: 720, model: kb4 (Kannala-Brandt),
   K: [1050, 1050, 640, 260], dist: [-0.1, -0.06, 0.2, -0.2]}
- {name: c, sensor: rectified, width: 640, height: 480, model: pinhole (no distortion),
   K: [569, 569, 336, 222], dist: []}
- {name: d, sensor: FLIR Blackfly S frame camera, width: 1440, height: 1080,
   model: radtan, K: [1181, 1181, 731, 569], dist: [-0.42, 0.18, 0.0, 0.0]}
- {name: e, sensor: DAVIS346 (paper), width: 346, height: 260, model: plumb_bob,
   K: [291.95, 292.73, 163.41, 130.17], dist: [],
   dist_as_printed_k1_k2_k3_p1_p2: [-0.427, 0.355, 0.000, 0.003, -0.233]}
""")
    lenses = {lens.name: lens.camera for lens in S.load_lenses(path)}
    assert sorted(lenses) == ['a', 'b', 'c', 'e']          # the frame camera left out
    assert lenses['a'].model == 'plumb_bob' and lenses['a'].D.tolist() == [
        -0.38, 0.15, 0.001, -0.002, 0.0]
    assert lenses['b'].model == 'equidistant' and lenses['b'].size == (1280, 720)
    assert lenses['b'].cy == 260 and lenses['b'].D[3] == -0.2
    assert lenses['c'].model == 'plumb_bob' and not lenses['c'].D.any()
    np.testing.assert_array_equal(lenses['e'].D, FOLDING_LENS.D)
    assert len(S.load_lenses(path, event_cameras_only=False)) == 5
    path.write_text('- {name: f, width: 10, height: 10, model: division, K: [1, 1, 5, 5]}\n')
    with pytest.raises(ValueError, match="unknown model 'division'"):
        S.load_lenses(path)
