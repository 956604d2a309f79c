"""Sensors whose ON and OFF thresholds differ (every real one): the signed IWE weighs the
two polarities alike."""

from dataclasses import replace

import numpy as np

from ibec3_ros.config import Ibec3Config
from ibec3_ros.core import iter_windows, process_window
from ibec3_ros.core.iwe import balanced_polarity
from ibec3_ros.sim import SensorSpec, preset, simulate


def test_weights_balance_the_polarities():
    p = np.array([1] * 37 + [-1] * 63, np.int8)
    w = balanced_polarity(p)
    assert w.dtype == np.float32
    assert np.isclose(w[p > 0].sum(), -w[p < 0].sum())
    assert np.isclose(np.abs(w).mean(), 1.0)
    assert np.all(np.sign(w) == p)
    np.testing.assert_array_equal(balanced_polarity(np.ones(5, np.int8)), np.ones(5))
    np.testing.assert_array_equal(balanced_polarity(-np.ones(5, np.int8)), -np.ones(5))
    assert balanced_polarity(np.zeros(0, np.int8)).size == 0


def accepted(sensor: SensorSpec) -> int:
    spec = preset('davis346_paper', duration_s=2.0, seed=2)
    sim = simulate(replace(spec, sensor=replace(spec.sensor, contrast_on=sensor.contrast_on,
                                                contrast_off=sensor.contrast_off)))
    cfg = Ibec3Config()
    return sum(process_window(w, cfg).accepted for w in
               iter_windows(sim.events, window_s=cfg.window_s, overlap=cfg.window_overlap))


def test_unequal_thresholds_keep_the_lattices():
    """ON thresholds 1.7x the OFF ones (a DAVIS346's 37 % ON events) and an instant
    photoreceptor: with the polarities weighed alike as many windows pass as with equal
    thresholds (without, the OFF edges dominate and most lattices are lost)."""
    equal = accepted(SensorSpec(contrast_on=0.27, contrast_off=0.27))
    unequal = accepted(SensorSpec(contrast_on=0.34, contrast_off=0.20))
    assert equal >= 6
    assert unequal >= 0.7 * equal, (unequal, equal)
