"""ROS-free core of ibec3_ros: numpy, scipy and OpenCV only.

One module per stage of the IBEC3 pipeline (paper Fig. 2):

- :mod:`.events`: event batches and time windows;
- :mod:`.iwe` and :mod:`.motion`: warping, the IWE, contrast maximization;
- :mod:`.quality`: window sharpness and rejection reasons;
- :mod:`.corners`: checkerboard corners on the IWE;
- :mod:`.views` and :mod:`.calibration`: view selection and OpenCV calibration;
- :mod:`.camera_info`: the camera_info YAML;
- :mod:`.camera`: camera models and the ray error metric;
- :mod:`.pipeline`: all stages on one window, and a calibration session.
"""

from .calibration import CalibrationResult, calibrate
from .camera import CameraModel, RayError, ray_error
from .camera_info import CameraInfo, read_camera_info, write_camera_info
from .corners import BoardDetection, CornerParams, detect_board, object_points
from .events import EventBatch, EventWindow, WindowCutter, concatenate, iter_windows
from .iwe import compute_iwe
from .motion import MotionFit, fit_velocity
from .pipeline import CalibrationSession, WindowResult, process_window
from .quality import REJECTION_REASONS, measure_quality
from .views import ViewDatabase

__all__ = [
    'BoardDetection', 'CalibrationResult', 'CalibrationSession', 'CameraInfo', 'CameraModel',
    'CornerParams', 'EventBatch', 'EventWindow', 'MotionFit', 'REJECTION_REASONS', 'RayError',
    'ViewDatabase', 'WindowCutter', 'WindowResult', 'calibrate', 'compute_iwe', 'concatenate',
    'detect_board', 'fit_velocity', 'iter_windows', 'measure_quality', 'object_points',
    'process_window', 'ray_error', 'read_camera_info', 'write_camera_info',
]
