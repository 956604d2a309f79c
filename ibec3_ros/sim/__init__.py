"""Event camera simulator: a printed checkerboard waved by hand in front of a known camera.

Apart from the numerical core (the pipeline never uses it); tests, benchmarks, the demo
and ``ibec3 simulate`` do. One module each:

- :mod:`.scene`: the board, the hand holding it, people walking past behind it;
- :mod:`.motion`: hand-like waving and constant-velocity trajectories;
- :mod:`.render`: exact ray casting through the lens, box-filtered rendering;
- :mod:`.sensor`: the pixel model and the sensor presets (ideal, indoor, dim, flicker);
- :mod:`.simulate`: the events of a simulation spec;
- :mod:`.presets`: named simulations, scenes for any camera, published lenses;
- :mod:`.bags`: a simulation written as a ROS 2 bag with its ground truth.
"""

from .motion import LinearTrajectory, MotionSpec, Trajectory, rotation_matrix
from .presets import PRESETS, PublishedLens, camera_scene, load_lenses, preset
from .render import render_intensity, scene_rays
from .scene import BoardSpec, PasserBy, board_object_points, passers_by
from .sensor import SENSOR_PRESETS, SensorSpec, pixel_thresholds
from .simulate import SimulationResult, SimulationSpec, simulate

__all__ = [
    'BoardSpec', 'SensorSpec', 'MotionSpec', 'PasserBy', 'SimulationSpec', 'Trajectory',
    'LinearTrajectory', 'SimulationResult', 'passers_by', 'PRESETS', 'SENSOR_PRESETS',
    'preset', 'camera_scene', 'simulate', 'render_intensity', 'scene_rays',
    'board_object_points', 'rotation_matrix', 'PublishedLens', 'load_lenses',
    'pixel_thresholds',
]
