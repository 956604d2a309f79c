"""Calibration on synthetic corners with a known answer, outlier views, camera_info YAML."""

import numpy as np
import pytest

from conftest import centre_only_views, fit
from ibec3_ros.core.calibration import MIN_ORIENTATION_DIVERSITY, orientation_diversity
from ibec3_ros.core.camera import CameraModel, Rectifier, ray_error
from ibec3_ros.core.camera_info import (CameraInfo, from_yaml, read_camera_info, to_yaml,
                                        write_camera_info)
from ibec3_ros.core.corners import object_points
from ibec3_ros.sim import rotation_matrix
from ibec3_ros.errors import CalibrationError, CameraInfoError

CAMERAS = {
    'plumb_bob': CameraModel(346, 260, np.array([[292., 0, 163], [0, 293, 130], [0, 0, 1]]),
                             np.array([-0.43, 0.21, 0.0012, -0.0008, -0.04]), 'plumb_bob'),
    'rational_polynomial': CameraModel(
        346, 260, np.array([[300., 0, 170], [0, 301, 128], [0, 0, 1]]),
        np.array([-0.3, 0.08, 0.001, -0.001, 0.01, 0.05, 0.01, 0.002]), 'rational_polynomial'),
    'equidistant': CameraModel(346, 260, np.array([[168., 0, 170.5], [0, 168.5, 127], [0, 0, 1]]),
                               np.array([0.035, -0.012, 0.006, -0.002]), 'equidistant'),
}


def synthetic_views(camera, n=30, noise=0.05, seed=0):
    rng = np.random.default_rng(seed)
    obj = object_points(8, 6, 0.03).astype(float)
    centre = np.array([0.105, 0.075, 0])
    views = []
    while len(views) < n:
        R = rotation_matrix(*np.radians(rng.uniform([-35, -35, -40], [35, 35, 40])))
        z = rng.uniform(0.3, 0.7) if camera.model != 'equidistant' else rng.uniform(0.2, 0.4)
        xy = rng.uniform(-0.6, 0.6, 2) * z
        pts = (obj - centre) @ R.T + [xy[0], xy[1], z]
        uv = camera.project(pts)
        if np.all((uv > 2) & (uv < [camera.width - 3, camera.height - 3])):
            views.append(uv + rng.normal(0, noise, uv.shape))
    return views, obj


@pytest.mark.parametrize('model', sorted(CAMERAS))
def test_recovers_the_camera(model):
    cam = CAMERAS[model]
    views, obj = synthetic_views(cam)
    res = fit(views, obj, (346, 260), model=model)
    err = ray_error(cam, res.camera)
    assert res.rms_px < 0.1
    assert np.all(np.abs(err.focal_error_pct) < 0.3)
    assert err.mean_px < 0.2
    assert {'fx', 'fy', 'cx', 'cy', 'k1'} <= set(res.std)
    assert all(np.isfinite(v) and v > 0 for v in res.std.values())


def test_outlier_view_is_dropped():
    cam = CAMERAS['plumb_bob']
    views, obj = synthetic_views(cam, n=20)
    views[7] = views[7] + np.random.default_rng(1).normal(0, 2.0, views[7].shape)
    res = fit(views, obj, (346, 260))
    assert 7 in res.views_dropped
    assert 7 not in res.views_used
    assert res.rms_px < 0.1


def test_too_few_views_and_bad_input_raise():
    cam = CAMERAS['plumb_bob']
    views, obj = synthetic_views(cam, n=3)
    with pytest.raises(CalibrationError, match='at least'):
        fit(views, obj, (346, 260), min_views=4)
    with pytest.raises(CalibrationError, match='corners'):
        fit([v[:10] for v in views] * 2, obj, (346, 260))
    with pytest.raises(CalibrationError, match='model'):
        fit(views, obj, (346, 260), model='pinhole')


@pytest.mark.parametrize('model', sorted(CAMERAS))
def test_views_of_one_orientation_are_refused(model):
    """One pose repeated, or boards all parallel to the image, leave the focal length
    free (OpenCV would still answer, e.g. fx 50 with a std of 0.05 for the rational
    model): a CalibrationError that says so, every model."""
    cam = CAMERAS[model]
    (view,), obj = synthetic_views(cam, n=1)
    rng = np.random.default_rng(1)
    repeated = [view + rng.normal(0, 0.1, view.shape) for _ in range(8)]
    with pytest.raises(CalibrationError, match='one orientation'):
        fit(repeated, obj, (346, 260), min_views=4, model=model)
    R = rotation_matrix(0.0, 0.0, np.radians(5))
    parallel = [cam.project((obj - [0.105, 0.075, 0]) @ R.T + [dx, dy, z])
                for dx, dy, z in [(0, 0, .5), (.05, 0, .5), (0, .05, .6), (-.05, .03, .45),
                                  (.03, -.04, .55)]]
    with pytest.raises(CalibrationError, match='one orientation'):
        fit(parallel, obj, (346, 260), min_views=4, model=model)


def test_orientation_diversity_separates_waved_from_held_boards():
    cam = CAMERAS['plumb_bob']
    views, obj = synthetic_views(cam, n=30)
    waved = orientation_diversity(views, obj, (346, 260))
    tilted = [cam.project((obj - [0.105, 0.075, 0]) @ rotation_matrix(*np.radians(a)).T
                          + [0, 0, .5]) for a in [(0, 0, 0), (15, 0, 0), (0, 15, 0)]]
    three = orientation_diversity(tilted, obj, (346, 260))
    assert waved > 0.05 and three > 3 * MIN_ORIENTATION_DIVERSITY
    assert orientation_diversity(views[:1] * 6, obj, (346, 260)) < 1e-9
    fit(tilted * 2, obj, (346, 260), min_views=4)      # three orientations are enough


@pytest.mark.parametrize('model', sorted(CAMERAS))
def test_camera_info_round_trip_and_layout(model, tmp_path):
    info = CameraInfo.from_camera(CAMERAS[model], 'davis346')
    text = to_yaml(info)
    keys = [line.split(':')[0] for line in text.splitlines() if not line.startswith(' ')]
    assert keys == ['image_width', 'image_height', 'camera_name', 'camera_matrix',
                    'distortion_model', 'distortion_coefficients', 'rectification_matrix',
                    'projection_matrix']
    back = from_yaml(text)
    np.testing.assert_array_equal(back.camera.K, info.camera.K)
    np.testing.assert_array_equal(back.camera.D, info.camera.D)
    np.testing.assert_array_equal(back.P, info.P)
    assert back.camera.model == model and back.camera_name == 'davis346'
    assert np.allclose(info.R, np.eye(3)) and info.P[2, 2] == 1 and info.P[0, 3] == 0


def test_camera_info_written_atomically_with_backup(tmp_path):
    path = tmp_path / 'camera_info' / 'cam.yaml'
    first = CameraInfo.from_camera(CAMERAS['plumb_bob'], 'cam')
    write_camera_info(path, first)
    second = CameraInfo.from_camera(CAMERAS['plumb_bob'].with_K(
        CAMERAS['plumb_bob'].K * [[1.01], [1.01], [1]]), 'cam')
    write_camera_info(path, second)
    assert read_camera_info(path).camera.fx == pytest.approx(second.camera.fx)
    assert read_camera_info(path.with_name('cam.yaml.bak')).camera.fx == pytest.approx(
        first.camera.fx)
    assert sorted(p.name for p in path.parent.iterdir()) == ['cam.yaml', 'cam.yaml.bak']


@pytest.mark.parametrize('text, match', [
    ('[1, 2]', 'mapping'), ('image_width: 3', 'image_height'),
    ('image_width: 3\nimage_height: 2\ndistortion_model: nope\n', 'distortion_model'),
    ('image_width: 3\nimage_height: 2\ncamera_matrix: {rows: 3, cols: 3, data: [1, 2]}\n',
     'camera_matrix')])
def test_bad_camera_info_is_a_clear_error(text, match):
    with pytest.raises(CameraInfoError, match=match):
        from_yaml(text)


def test_valid_fraction_of_folding_and_sane_models():
    K = np.array([[150., 0, 173], [0, 150, 130], [0, 0, 1]])
    # r (1 - 0.5 r^2) turns back at r = 0.82: beyond it two rays share a pixel.
    folding = CameraModel(346, 260, K, np.array([-0.5, 0, 0, 0, 0]), 'plumb_bob')
    assert folding.valid_fraction() < 0.5
    mask = folding.valid_mask(step_px=4)
    assert mask[65 // 4, 173 // 4] and not mask[0, 0]       # the centre valid, a corner not
    for camera in CAMERAS.values():
        assert camera.valid_fraction() == 1.0


def test_pixels_that_do_not_invert_leave_the_rest_of_the_image_valid():
    """A fisheye fit (usloam's DAVIS240 lens, calibrated from events) whose undistortion
    does not converge in the outermost pixel row: those pixels are invalid, the others
    not, on any grid; the events' refinement needs a one-pixel grid."""
    K = np.array([[198.29, 0, 130.87], [0, 198.26, 111.57], [0, 0, 1]])
    camera = CameraModel(240, 180, K, np.array([-0.0773, 0.1208, -0.0978, -0.1111]),
                         'equidistant')
    fine = camera.valid_mask(step_px=1)
    assert not fine[0, 0] and fine[90, 120]
    assert abs(fine.mean() - camera.valid_fraction(step_px=2)) < 0.01
    assert fine.mean() > 0.99
    Rectifier.from_camera(camera)       # raised: no pixel maps to a ray


def test_a_model_that_folds_is_not_returned():
    """Seed 0: the full plumb_bob fit of these central views has k3 = -4.5, which folds
    the whole periphery; holding k3 at 0 gives a model valid everywhere."""
    truth = CameraModel(346, 260, np.array([[150., 0, 173], [0, 150, 130], [0, 0, 1]]),
                        np.array([0.02, -0.01, 0.005, -0.002]), 'equidistant')
    views, obj = centre_only_views(truth)
    from ibec3_ros.core.calibration import _calibrate_once, held_out_rms
    full = _calibrate_once(obj, views, (346, 260), 'plumb_bob', (), None)[0]
    assert full.valid_fraction() < 0.5          # the situation of the issue
    result = fit(views, obj, (346, 260), model='plumb_bob')
    assert result.valid_fraction >= 0.999 and 'k3' in result.fixed_terms
    assert result.camera.D[4] == 0.0
    assert abs(result.camera.fx / 150 - 1) < 0.02
    # Held-out error: finite, and no better for the folding fit than for the kept one.
    kept = held_out_rms(obj, views, (346, 260), 'plumb_bob', result.fixed_terms)
    assert np.isfinite(kept) and kept < 1.0


def test_the_report_draws_any_model(tmp_path):
    """A model that cannot undistort the sample view's corners (NaN) still gives a report."""
    from ibec3_ros.core.calibration import CalibrationResult
    from ibec3_ros.core.views import View
    from ibec3_ros.report import render_report
    K = np.array([[150., 0, 173], [0, 150, 130], [0, 0, 1]])
    # The wild fisheye coefficients of a fit whose board stayed central (the issue's).
    folding = CameraModel(346, 260, K, np.array([0.072, -1.788, 20.37, -77.7]), 'equidistant')
    corners = np.stack(np.meshgrid(np.linspace(5, 340, 8), np.linspace(5, 255, 6)),
                       -1).reshape(-1, 2)
    view = View(corners, np.zeros(4), 1.0, 0, 0, np.zeros((260, 346), np.uint8))
    result = CalibrationResult(folding, 0.1, np.array([0.1]), {}, [0],
                               residuals=[np.zeros((48, 2))],
                               valid_fraction=folding.valid_fraction())
    png = render_report([view], result, cols=8)
    assert png[:8] == b'\x89PNG\r\n\x1a\n'


def test_projection_matrix_of_a_folding_fisheye_is_finite():
    from ibec3_ros.core.camera_info import projection_matrix
    K = np.array([[150., 0, 173], [0, 150, 130], [0, 0, 1]])
    wild = CameraModel(346, 260, K, np.array([0.072, -1.788, 20.37, -77.7]), 'equidistant')
    # Valid only inside its fold (theta 0.50 rad, 69 px from the centre): 16.7 % of the image.
    assert 0.16 < wild.valid_fraction() < 0.175
    P = projection_matrix(wild)
    assert np.all(np.isfinite(P)) and np.allclose(P[:, :3], K)


# The IBEC3 paper's own frame-based DAVIS346 calibration: its free-k3 polynomial turns back
# in the outermost corners of the image (valid on 99.1 %).
PAPER_LENS = CameraModel(346, 260, np.array([[291.95, 0, 163.41], [0, 292.73, 130.17],
                                             [0, 0, 1]]),
                         np.array([-0.427, 0.355, 0.000, 0.003, -0.233]), 'plumb_bob')


def test_a_lens_that_folds_only_where_no_view_was_keeps_its_terms():
    """The rule of the issue: a model may turn back outside the views' region (plus a
    margin), and k3 stays free when the views need it."""
    # The simulator's view of such a lens: no board is seen beyond the fold.
    valid = PAPER_LENS.valid_mask(step_px=1)
    views, obj = synthetic_views(PAPER_LENS, n=60, noise=0.05, seed=3)
    views = [v for v in views if valid[np.round(v[:, 1]).astype(int),
                                       np.round(v[:, 0]).astype(int)].all()][:40]
    res = fit(views, obj, (346, 260))
    assert res.fixed_terms == ()
    assert 0.98 < res.valid_fraction < 0.999
    assert ray_error(PAPER_LENS, res.camera).mean_px < 0.1
    support = res.support
    assert support.map.shape == (130, 173)
    assert abs(support.covered_fraction + support.extrapolated_fraction
               + support.folding_fraction - 1) < 1e-9
    assert 0.001 < support.folding_fraction < 0.02 and support.covered_fraction > 0.5
    chosen = [c for c in res.candidates if c.chosen]
    assert len(chosen) == 1 and chosen[0].fixed_terms == ()
    held = {c.fixed_terms: c.held_out_px for c in res.candidates}
    assert held[()] < held[('k3',)]                        # k3 earns its place
    assert 'folds on' in res.model_note() and 'held-out' in res.model_note()


def test_terms_the_views_do_not_support_are_held_at_zero():
    """A lens without k3, views of modest noise: a free k3 fits noise only, so the
    held-out comparison keeps the simpler model."""
    lens = CameraModel(346, 260, np.array([[260., 0, 171], [0, 261, 128], [0, 0, 1]]),
                       np.array([-0.36, 0.13, 0.0004, -0.0003, 0.0]), 'plumb_bob')
    views, obj = synthetic_views(lens, n=30, noise=0.15, seed=5)
    res = fit(views, obj, (346, 260))
    assert 'k3' in res.fixed_terms and res.camera.D[4] == 0.0
    assert 'k3' not in res.std
    assert ray_error(lens, res.camera).mean_px < 0.15


def _candidates(fixed_terms, value, std):
    """Fake fits of an equidistant lens, one per set of held terms: every free term
    fitted to ``value`` with standard deviation ``std``."""
    options = []
    for fixed in fixed_terms:
        D = np.array([0.0 if f'k{i}' in fixed else value for i in range(1, 5)])
        camera = CameraModel(346, 260, np.array([[200., 0, 173], [0, 200, 130], [0, 0, 1]]),
                             D, 'equidistant')
        std_by_name = {f'k{i}': std for i in range(1, 5) if f'k{i}' not in fixed}
        options.append(((camera, 0.1, None, std_by_name), fixed))
    return options


@pytest.mark.parametrize('held_means, chosen', [
    # Not monotone: holding k4 alone predicts the views held out worse, holding k3 and
    # k4 better than the full model: they are not supported.
    ((1.00, 1.10, 0.95), 2),
    # Not monotone, and holding k3 and k4 worse too: the full model is.
    ((1.00, 1.10, 1.05), 0),
    # Held-out errors alike: the simplest.
    ((1.00, 1.00, 1.00), 2),
])
def test_every_simpler_candidate_is_compared(held_means, chosen):
    from ibec3_ros.core.calibration import _supported_terms
    options = _candidates([(), ('k4',), ('k3', 'k4')], value=0.01, std=1.0)
    noise = np.random.default_rng(3).normal(0.0, 0.01, 40)
    held = [mean + noise for mean in held_means]   # paired: the same views in each
    assert _supported_terms(options, held, [0, 1, 2], 'equidistant', [0.0] * 3) == chosen


def test_a_significant_term_is_kept_even_where_holding_it_predicts_a_hair_better():
    """Both must agree to drop a term: a k4 fitted at 50 standard deviations stays."""
    from ibec3_ros.core.calibration import _supported_terms
    options = _candidates([(), ('k4',), ('k3', 'k4')], value=0.5, std=0.01)
    noise = np.random.default_rng(4).normal(0.0, 0.01, 40)
    held = [1.00 + noise, 0.99 + noise, 0.98 + noise]
    assert _supported_terms(options, held, [0, 1, 2], 'equidistant', [0.0] * 3) == 0


def test_covered_region_is_the_union_of_the_boards():
    from ibec3_ros.core.calibration import covered_region
    j, i = np.mgrid[0:6, 0:8]
    grid = np.stack([i * 10.0 + 50, j * 10.0 + 40], -1).reshape(-1, 2)
    region = covered_region([grid], 8, 6, (346, 260), squares=1)
    # The checkered area: one square beyond the outer corners on every side.
    assert region[40, 50] and region[32, 42] and not region[25, 50] and not region[40, 135]
    assert abs(region.sum() - 90 * 70) < 0.05 * 90 * 70
    corners_only = covered_region([grid], 8, 6, (346, 260))
    assert corners_only[45, 55] and not corners_only[35, 45]
    assert abs(corners_only.sum() - 70 * 50) < 0.05 * 70 * 50
    grown = covered_region([grid], 8, 6, (346, 260), margin_px=10, squares=1)
    assert grown[25, 50] and grown.sum() > region.sum()
    far = covered_region([grid + [240, 175]], 8, 6, (346, 260), squares=1)
    assert far.sum() < region.sum()                        # clipped by the image border


def partial(view, cols, rows, rng):
    """A random block of at least 3 x 3 of a view's corners, renumbered from the board's
    first corner (as the detector places a block it cannot place otherwise); NaN
    elsewhere."""
    g = np.asarray(view).reshape(rows, cols, 2)
    h, w = rng.integers(3, rows + 1), rng.integers(3, cols)
    r0, c0 = rng.integers(0, rows - h + 1), rng.integers(0, cols - w + 1)
    out = np.full_like(g, np.nan)
    out[:h, :w] = g[r0:r0 + h, c0:c0 + w]
    return out.reshape(-1, 2)


@pytest.mark.parametrize('model', ['plumb_bob', 'equidistant'])
def test_partial_views_calibrate_wherever_their_block_lies_on_the_board(model):
    # Each view has a pose of its own: a block of the board is the same plane whichever
    # corner it is numbered from, so a partial view needs no place on the board.
    cam = CAMERAS[model]
    views, obj = synthetic_views(cam)
    rng = np.random.default_rng(3)
    mixed = [partial(v, 8, 6, rng) if k % 2 else v for k, v in enumerate(views)]
    res = fit(mixed, obj, (346, 260), model=model)
    err = ray_error(cam, res.camera)
    assert res.views_dropped == [] and res.rms_px < 0.1
    assert np.all(np.abs(err.focal_error_pct) < 0.3) and err.mean_px < 0.2
    assert sum(len(r) for r in res.residuals) == sum(
        int(np.isfinite(v).all(1).sum()) for v in mixed)
    # A corner half-seen, a hole in the block seen, or too few corners: refused by name.
    for bad, match in ((np.where(np.arange(48)[:, None] == [[5, 99]], np.nan, views[0]),
                        'non-finite'),
                       (np.where(np.arange(48)[:, None] == 20, np.nan, views[0]),
                        'non-finite'),
                       (np.where(np.arange(48)[:, None] < 45, np.nan, views[0]),
                        'corners seen')):
        with pytest.raises(CalibrationError, match=match):
            fit([bad] + views[1:], obj, (346, 260), model=model)


def test_the_independent_fits_give_the_same_result_through_another_map():
    """The reduced models and the held-out folds go through ``map_fits`` (the offline
    tool's process pool): evaluated in another order, in threads, the result is the same
    to the last bit, and every fold of every admissible candidate went that way."""
    from concurrent.futures import ThreadPoolExecutor
    from ibec3_ros.core import calibration
    cam = CAMERAS['plumb_bob']
    views, obj = synthetic_views(cam, n=20, seed=3)
    tasks = []

    def backwards(fn, items):
        items = list(items)
        tasks.extend(fn.__name__ for _ in items)
        return list(reversed([fn(item) for item in reversed(items)]))

    base = fit(views, obj, (346, 260))
    other = fit(views, obj, (346, 260), map_fits=backwards)
    with ThreadPoolExecutor(2) as pool:
        threaded = fit(views, obj, (346, 260), map_fits=pool.map)
    for res in (other, threaded):
        assert np.array_equal(res.camera.K, base.camera.K)
        assert np.array_equal(res.camera.D, base.camera.D)
        assert res.fixed_terms == base.fixed_terms and res.candidates == base.candidates
    held_out = [c for c in base.candidates if np.isfinite(c.held_out_px)]
    assert len(held_out) >= 2      # a real choice between models was made here
    assert tasks.count('_fold_squares') == 5 * len(held_out)
    assert tasks.count('_reduced_fit') == len(calibration._REDUCTIONS['plumb_bob'])


@pytest.mark.parametrize('model', sorted(CAMERAS))
def test_a_fit_without_standard_deviations_is_the_same_fit(model):
    """The held-out folds skip OpenCV's covariance (it costs more than the fit): the
    model, poses and residuals are those of the fit that has it, to the last bit."""
    from ibec3_ros.core.calibration import _calibrate_once
    cam = CAMERAS[model]
    views, obj = synthetic_views(cam, n=12, seed=5)
    fixed = () if model == 'equidistant' else ('k3',)
    full = _calibrate_once(obj, views, (346, 260), model, fixed, None)
    bare = _calibrate_once(obj, views, (346, 260), model, fixed, None, with_std=False)
    assert full[3] and bare[3] == {}
    assert np.array_equal(full[0].K, bare[0].K) and np.array_equal(full[0].D, bare[0].D)
    assert full[1] == bare[1] and np.array_equal(full[2], bare[2])
    assert all(np.array_equal(a, b) for a, b in zip(full[4] + full[5], bare[4] + bare[5]))


@pytest.mark.parametrize('model', ['plumb_bob', 'equidistant'])
def test_the_selection_before_refinement_skips_only_the_covariance(model):
    """'valid' (the passes before the last refinement) chooses without the terms'
    significance, so it fits without OpenCV's covariance: no standard deviations, and the
    model it returns is the fit with them, to the last bit."""
    from ibec3_ros.core.calibration import _calibrate_once
    cam = CAMERAS[model]
    views, obj = synthetic_views(cam, n=16, seed=4)
    views[5] = views[5] + np.random.default_rng(2).normal(0, 2.0, views[5].shape)
    quick = fit(views, obj, (346, 260), model=model, selection='valid')
    assert quick.std == {} and 5 in quick.views_dropped
    full = _calibrate_once(obj, [views[k] for k in quick.views_used], (346, 260), model,
                           quick.fixed_terms, None)
    assert full[3]
    assert np.array_equal(full[0].K, quick.camera.K)
    assert np.array_equal(full[0].D, quick.camera.D)
    assert full[1] == quick.rms_px


def test_the_selection_before_refinement_fits_simpler_models_only_where_needed(monkeypatch):
    """'valid' keeps the most terms that do not fold where the views were: when the full
    fit does not, the simpler ones are not fitted at all (they cost as much as it); where
    it does, they are."""
    from ibec3_ros.core import calibration
    fitted = []
    reduced_fit = calibration._reduced_fit
    monkeypatch.setattr(calibration, '_reduced_fit',
                        lambda task: fitted.append(task[4]) or reduced_fit(task))
    views, obj = synthetic_views(CAMERAS['plumb_bob'], n=16, seed=4)
    quick = fit(views, obj, (346, 260), model='plumb_bob', selection='valid')
    assert fitted == [] and quick.fixed_terms == ()
    assert [c.chosen for c in quick.candidates] == [True]
    full = fit(views, obj, (346, 260), model='plumb_bob')
    assert fitted == [('k3',), ('k2', 'k3')] and len(full.candidates) == 3
    assert np.array_equal(full.camera.K, quick.camera.K) == (full.fixed_terms == ())
    fitted.clear()
    # Every model taken to fold where the views were: the simpler ones are needed.
    monkeypatch.setattr(calibration, '_MAX_FOLD_IN_COVERED', -1.0)
    folding = fit(views, obj, (346, 260), model='plumb_bob', selection='valid')
    assert fitted == [('k3',), ('k2', 'k3')] and len(folding.candidates) == 3


@pytest.mark.parametrize('model', sorted(CAMERAS))
def test_the_intrinsics_covariance_is_opencvs_with_the_correlations(model):
    cam = CAMERAS[model]
    views, obj = synthetic_views(cam, n=20)
    res = fit(views, obj, (346, 260), model=model)
    cov = res.covariance
    assert cov.names[:4] == ('fx', 'fy', 'cx', 'cy')
    assert set(cov.names[4:]) == {n for n in res.std if n not in ('fx', 'fy', 'cx', 'cy')}
    np.testing.assert_allclose(cov.matrix, cov.matrix.T)
    assert np.all(np.linalg.eigvalsh(cov.matrix) > 0)
    # OpenCV's own standard deviations (the rational model's 8 terms from 20 views are
    # all but degenerate, k2 +-150, and OpenCV's inverse of it is another).
    if model == 'plumb_bob':
        for name, value in cov.std().items():
            assert value == pytest.approx(res.std[name], rel=1e-4)


def test_the_intrinsics_covariance_holds_the_errors_of_independent_noise():
    # Fisheye fits of 8 noise draws: the intrinsics' errors against the truth, in units
    # of their standard deviations, have rms about 1 (the z-scores of 8 x 4 values; 0.78
    # here, where the fisheye standard deviations the model choice reads, whose variance
    # counts each corner twice, give 0.55).
    from ibec3_ros.core.calibration import _calibrate_once, intrinsics_covariance
    cam = CAMERAS['equidistant']
    z = []
    for seed in range(8):
        views, obj = synthetic_views(cam, n=20, noise=0.2, seed=40 + seed)
        fitted, _, _, _, rvecs, tvecs, _ = _calibrate_once(obj, views, (346, 260),
                                                           'equidistant', (), None,
                                                           with_std=False)
        std = intrinsics_covariance(fitted, obj, views, rvecs, tvecs).std()
        z += [(fitted.intrinsic(n) - cam.intrinsic(n)) / std[n]
              for n in ('fx', 'fy', 'cx', 'cy')]
    assert 0.65 < float(np.sqrt(np.mean(np.square(z)))) < 1.5


def test_the_expected_ray_error_holds_the_errors_of_independent_noise():
    # Pinhole fits of 8 noise draws: their ray errors against the truth, where the views
    # were, against what each fit's own covariance expects. The expectation is a mean
    # over the covariance's spread, so single draws fall either side of it; their mean
    # ratio is about 1 (1.17 here) if the propagation is right, and a propagation off by
    # a factor 2 (a variance taken for a standard deviation, a missing focal scale)
    # leaves the bounds.
    cam = CAMERAS['plumb_bob']
    ratios = []
    for seed in range(8):
        views, obj = synthetic_views(cam, n=20, noise=0.3, seed=60 + seed)
        res = fit(views, obj, (346, 260), model='plumb_bob', fix_k3=True)
        expected = res.expected_error
        assert expected is not None and 0 < expected.covered_px <= expected.valid_px * 1.5
        covered = np.kron(res.support.map == res.support.COVERED,
                          np.ones((2, 2), bool))[:260, :346]
        ratios.append(ray_error(cam, res.camera, region=covered).mean_px / expected.covered_px)
    assert 0.6 < float(np.mean(ratios)) < 1.6
    assert 'expected ray error' in res.model_note()


def test_the_expected_ray_error_follows_the_covariance():
    from dataclasses import replace
    from ibec3_ros.core.calibration import expected_ray_error
    cam = CAMERAS['plumb_bob']
    views, obj = synthetic_views(cam, n=20, noise=0.1)
    res = fit(views, obj, (346, 260), model='plumb_bob', fix_k3=True)
    once = expected_ray_error(res.camera, res.covariance, res.support)
    assert once == expected_ray_error(res.camera, res.covariance, res.support)   # seeded
    # Same draws, four times the covariance: twice the error (the model is all but linear
    # over so small a spread; with k3 free, its extrapolation is not: 2.18 times over the
    # whole image).
    wider = expected_ray_error(res.camera, replace(res.covariance,
                                                   matrix=4 * res.covariance.matrix),
                               res.support)
    assert wider.covered_px == pytest.approx(2 * once.covered_px, rel=0.02)
    assert wider.valid_px == pytest.approx(2 * once.valid_px, rel=0.02)
    still = expected_ray_error(res.camera, replace(res.covariance,
                                                   matrix=0 * res.covariance.matrix),
                               res.support)
    assert still.covered_px == pytest.approx(0, abs=1e-9)
    assert expected_ray_error(res.camera, None, res.support) is None
