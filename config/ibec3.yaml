# Default parameters of ibec3_ros, in ROS 2 params-file form.
# The node (ros2 run ibec3_ros ibec3_node --ros-args --params-file this.yaml) and the
# command line (ibec3 calibrate --config this.yaml) read the same file; every parameter
# is documented in README.md (Parameters) and in ibec3_ros/config.py.
/**/ibec3:   # the node named ibec3 in any namespace
  ros__parameters:
    # --- input (node only) ---
    event_topic: /dvs/events          # event stream to calibrate from
    event_type: auto                  # auto | dvs_msgs/msg/EventArray | event_camera_msgs/msg/EventPacket
    event_qos: auto                   # auto (follow the publishers) | best_effort | reliable
    sensor_width: 0                   # pixels; 0 = from the messages
    sensor_height: 0
    buffer_max_events: 20000000       # callbacks drop the oldest events beyond this
    buffer_max_s: 3.0                 # ... or beyond this much time
    max_pending_windows: 3            # the workers drop the oldest windows beyond this (latency)
    worker_threads: 1                 # threads processing windows (this machine: 1 is fastest)
    worker_processes: -1              # processes running them: -1 one per camera of a rig, 0 none

    # --- output (node only) ---
    camera_name: event_camera         # camera_info_manager name of the camera ([A-Za-z0-9_])
    camera_info_url: 'file://${ROS_HOME}/camera_info/${NAME}.yaml'  # as camera_info_manager
    frame_id: camera                  # frame_id of every message published
    set_camera_info_service: ''       # e.g. /event_camera/set_camera_info; '' = do not send
    status_period_s: 0.5              # ~/status rate
    publish_detections: true          # ~/detections (bgr8) for every processed window

    # --- board ---
    board_cols: 8                     # inner corners per row (aprilgrid: tags, tagCols)
    board_rows: 6                     # inner corners per column (aprilgrid: tags, tagRows)
    square_size_m: 0.03               # side of one square, metres (aprilgrid: tagSize)
    board_type: checkerboard          # checkerboard | charuco ((cols+1) x (rows+1) squares) | aprilgrid
    marker_size_m: 0.022              # charuco: side of one marker, metres
    aruco_dictionary: 4x4_50          # charuco: camera_calibration's --aruco_dict (4x4_50, 5x5_100, ...)
    charuco_legacy: false             # charuco: OpenCV's layout before 4.6 (calib.io's boards)
    tag_spacing: 0.3                  # aprilgrid: gap between tags in tag sizes (Kalibr's tagSpacing)
    target_file: ''                   # a Kalibr target YAML: the board's defaults ('' = none)

    # --- target ---
    target_motion: auto               # auto | moving (a waved board) | flashing (a screen)
    flicker_filter: auto              # auto (remove 100/120 Hz lamp flicker events) | off
    flash_refine_corners: true        # point-symmetry refinement of the flashing corners
    flash_min_contrast: 0.5           # flashing: (toggling - still) / toggling square counts

    # --- windows ---
    scale_to_sensor: true             # min_events and the speeds are for 346x260, scaled to the sensor
    burst_retry_gap_s: 0.005          # failed lattice: retry on each pixel's first event per burst (0 = off)
    window_s: 0.1                     # window duration (paper: fixed windows)
    window_overlap: 0.25              # fraction shared by consecutive windows
    min_events: 5000                  # fewer events: window rejected
    max_window_events: 400000         # more events: thinned evenly to this many (0 = all)
    corner_window_fraction: 0.5       # central part of the window whose IWE corners are found on

    # --- motion fit (contrast maximization) ---
    objective: r1                     # r1 (paper eq. 6) | variance
    r1_epsilon: 0.5                   # constant of R1's second term, in (0, 1)
    objective_sigma_px: 1.0           # Gaussian smoothing of the IWE in the objective
    max_speed_px_s: 2500.0            # fastest image motion searched
    max_fit_events: 12000             # events the optimizer uses (evenly subsampled)

    # --- window quality ---
    min_speed_px_s: 50.0              # paper: |v| < 50 px/s rejected
    min_motion_gain: 1.5              # IWE variance gain over zero motion needed
    max_edge_width_px: 4.0            # sharpness: mean IWE line width
    max_acceleration_shift_px: 0.25   # shorter corner span where the acceleration would shift corners more
    max_axis_angle_deg: 10.0          # paper: +-10 degrees, here of the board's own axes

    # --- corners ---
    corner_quality_level: 0.01        # Shi-Tomasi threshold, relative (relaxed)
    tau_spacing: 0.1                  # paper: spacing std/mean per row/column
    tau_orthogonality: 0.25           # mean |cos| between rows and columns (paper: 0.2)
    max_snap_fraction: 0.3            # snap distance, fraction of the corner spacing
    max_homography_residual: 0.12     # fraction of the spacing
    partial_boards: false             # keep a block of a board partly out of view

    # --- views and calibration ---
    coverage_min_distance: 0.1        # L1 distance of new views (camera_calibration: 0.2)
    min_views: 10                     # fewest views to calibrate from
    require_full_coverage: false      # true: as camera_calibration, full bars (or ready_views)
    ready_views: 80                   # calibrate whatever the coverage after this many
    max_views: 80                     # views kept at most
    distortion_model: plumb_bob       # plumb_bob | rational_polynomial | equidistant
    fix_k3: false                     # hold k3 at 0 (plumb_bob, rational_polynomial)
    outlier_mads: 4.0                 # drop views whose RMS is an outlier by this much
    refine_passes: 1                  # re-locate corners in undistorted space (0 = paper only)

    # --- rigs (several cameras) ---
    estimate_time_offset: true        # fit each camera's clock offset to the first camera's
    # A rig live (node only; string arrays, empty by default, which a params file cannot
    # write as []): one entry per camera, e.g.
    # event_topics: [/left/events, /right/events]   # replaces event_topic
    # image_topics: [/cam/image_raw]                 # frame cameras, after the event ones
    # camera_names: [left, right]                    # default: each topic's namespace
    # set_camera_info_services: ['', /right/set_camera_info]   # '' = not that camera
