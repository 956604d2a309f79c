"""``ibec3``: calibrate from recordings, inspect them, simulate one, play them over ROS 2,
or make a flashing board to show on a screen.

Subcommands (each has ``--help``):

- ``ibec3 calibrate INPUT... --board 8x6 --square 0.03``: camera_info YAML and a summary;
- ``ibec3 info INPUT...``: counts per event topic or recording;
- ``ibec3 simulate -o BAG``: a simulated DAVIS346 recording with its ground truth;
- ``ibec3 play INPUT...``: publish event messages with their recorded timing;
- ``ibec3 pattern --board 9x6 -o board.html``: a page that flashes a checkerboard.

An INPUT is a ROS 2 bag (folder, .db3, .mcap) or a recording of another supported kind
(jAER .aedat, AEDAT4, Prophesee .raw, HDF5), recognized by its content.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
import json
import logging
import math
from pathlib import Path
import sys

from . import __version__
from .errors import ArgumentError, Ibec3Error

__all__ = ['main', 'build_parser']

log = logging.getLogger('ibec3')


def _board(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split('x'))
    except ValueError:
        raise argparse.ArgumentTypeError(f'--board wants COLSxROWS of inner corners, got {text!r}')
    if cols < 3 or rows < 3:
        raise argparse.ArgumentTypeError('a board needs at least 3x3 inner corners')
    return cols, rows


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a number, got {text!r}')
    if not value > 0 or value == float('inf'):
        raise argparse.ArgumentTypeError(f'expected a positive number, got {text}')
    return value


def _flash_rate(text: str) -> float:
    value = _positive(text)
    if value > 60:
        raise argparse.ArgumentTypeError(f'a screen flashes at most at 60 Hz here, got {text}')
    return value


def _board_type_options(p: argparse.ArgumentParser) -> None:
    """--board-type, --marker, --aruco-dict and --tag-spacing (board_type, marker_size_m,
    aruco_dictionary, tag_spacing; camera_calibration's --charuco_marker_size and
    --aruco_dict, Kalibr's tagSpacing)."""
    p.add_argument('--board-type', choices=('checkerboard', 'charuco', 'aprilgrid'),
                   help='checkerboard, a ChArUco board of (COLS+1)x(ROWS+1) squares '
                   '(camera_calibration\'s --size for ChArUco), or an AprilGrid of COLSxROWS '
                   'tags of side --square (Kalibr\'s; default: the configuration\'s)')
    p.add_argument('--tag-spacing', type=float, metavar='RATIO',
                   help='AprilGrid: gap between tags in tag sizes (Kalibr\'s tagSpacing, '
                   'default 0.3)')
    p.add_argument('--charuco-legacy', action='store_true', default=None,
                   help='ChArUco: OpenCV\'s layout before 4.6 (calib.io\'s boards; with an '
                   'even number of rows of squares a white square at the top left)')
    p.add_argument('--marker', type=float, metavar='METRES',
                   help='ChArUco marker size in metres (camera_calibration\'s '
                   '--charuco_marker_size)')
    p.add_argument('--aruco-dict', metavar='NAME',
                   help='ChArUco markers\' dictionary, e.g. 4x4_50 or 5x5_100 '
                   '(camera_calibration\'s --aruco_dict)')


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='ibec3', description='Event camera calibration from raw events and a waved '
        'checkerboard (IBEC3).')
    parser.add_argument('--version', action='version', version=f'ibec3_ros {__version__}')
    parser.add_argument('--debug', action='store_true', help='debug logging')
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')

    from .io.recordings import supported_kinds_text
    inputs_help = f'recordings, recognized by content: {supported_kinds_text()}'
    p = sub.add_parser('calibrate', help='calibrate from recordings',
                       description='Calibrate intrinsics from one or more recordings of one '
                       'camera (all together: e.g. one still pose of a flashing board per '
                       'recording) and write a camera_info YAML. With --rig (or several '
                       '--topic): the cameras of a rig, each one input or one event topic of '
                       'a bag; every camera\'s intrinsics, the extrinsics relative to the '
                       'first camera and the clock offsets, written as camera_info YAMLs '
                       '(R and P of the stereo rectification for a pair) and a Kalibr '
                       'camchain.yaml.')
    p.add_argument('inputs', type=Path, nargs='+', metavar='INPUT', help=inputs_help)
    p.add_argument('--board', type=_board, help='inner corners as COLSxROWS (e.g. 8x6; an '
                   'AprilGrid: its tags)')
    p.add_argument('--square', type=float, metavar='METRES', help='square size in metres')
    p.add_argument('--target', type=Path, metavar='YAML',
                   help='the board from a Kalibr target YAML (aprilgrid or checkerboard; '
                   '--board, --square and --tag-spacing override it)')
    p.add_argument('--topic', action='append', metavar='TOPIC',
                   help='event topic (default: the only event topic); repeated: the cameras '
                   'of a rig, in order (the first is the reference)')
    p.add_argument('--rig', action='store_true',
                   help='the inputs (or the bag\'s event topics) are the cameras of a rig')
    p.add_argument('--image-topic', action='append', metavar='TOPIC',
                   help='a frame camera of the rig: a sensor_msgs/Image topic of a bag input '
                   '(repeated: several); its intrinsics from its frames, its extrinsics and '
                   'clock offset from windows of the first camera\'s events centred on its '
                   'frames')
    p.add_argument('--model', choices=('plumb_bob', 'rational_polynomial', 'equidistant'),
                   help='distortion model (default: plumb_bob)')
    p.add_argument('--target-motion', choices=('auto', 'moving', 'flashing'),
                   help='a waved board (moving), a still board flashing on a screen '
                   '(flashing), or decided per window (auto, the default)')
    p.add_argument('--partial-boards', action='store_true', default=None,
                   help='keep views of part of the board where the whole is not in view '
                   '(partial_boards)')
    _board_type_options(p)
    p.add_argument('-o', '--output', type=Path, default=None,
                   help='camera_info YAML to write (default: camera.yaml); with a rig, the '
                   'folder for every camera\'s YAML and camchain.yaml (default: rig)')
    p.add_argument('--camera-name', action='append', default=None,
                   help='camera_name in the YAML; with a rig, once per camera (default: the '
                   'topics\' namespaces, or cam0, cam1, ...)')
    p.add_argument('--report', type=Path, help='also write a PNG report here (a rig: one per '
                   'camera, REPORT_<camera>.png)')
    p.add_argument('--save', type=Path, metavar='DIR', help='also write calibrationdata.tar.gz '
                   '(every view\'s IWE and corners, ost.yaml, report, summary) into DIR (a '
                   'rig: DIR/<camera>/)')
    p.add_argument('-v', '--verbose', action='store_true', dest='verdicts',
                   help="print every window's verdict (accepted, or why not)")
    p.add_argument('--config', type=Path, help='ROS 2 params file (default: the installed '
                   'config/ibec3.yaml)')
    p.add_argument('--json', action='store_true', help='print a machine-readable summary')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    p.add_argument('-j', '--jobs', type=int, default=None, metavar='N',
                   help='worker processes (default: the cores, at most 4; 1: none)')

    p = sub.add_parser('info', help='count the events of recordings',
                       description='Per bag event topic: type, encoding, packets, events, '
                       'ON/OFF, triggers, sensor size, duration, rate, lost packets; per other '
                       'recording: kind, events, ON/OFF, sensor size, duration, rate.')
    p.add_argument('inputs', type=Path, nargs='+', metavar='INPUT', help=inputs_help)
    p.add_argument('--json', action='store_true')

    p = sub.add_parser('simulate', help='simulate a recording with ground truth',
                       description='Simulate a hand-waved checkerboard in front of a DAVIS346 '
                       'and write a ROS 2 bag plus ground_truth.yaml (camera_info format) in it.')
    p.add_argument('-o', '--output', type=Path, required=True, help='bag folder to create')
    from .sim import PRESETS
    from .sim import SENSOR_PRESETS
    p.add_argument('--preset', default='davis346_paper', choices=sorted(PRESETS))
    p.add_argument('--sensor', default='ideal', choices=sorted(SENSOR_PRESETS),
                   help='sensor behaviour: ideal DVS, or indoor / dim (thresholds, '
                   'photoreceptor lag, leak, shot noise, jitter, readout limit, a hand '
                   'holding a matte print); flicker: indoor under a 100 Hz lamp; busy: '
                   'indoor with people walking past behind the board')
    from .sim.rig import RIG_PRESETS
    p.add_argument('--rig', choices=sorted(RIG_PRESETS),
                   help='simulate a rig instead (one board, several cameras): one topic '
                   '/<camera>/events per camera, ground_truth_<camera>.yaml each')
    p.add_argument('--clock-offset', type=float, metavar='S',
                   help='with --rig: the other cameras\' clocks this many seconds ahead of '
                   "the first's (default: the rig's own, 0)")
    p.add_argument('--board', type=_board, help="the board's inner corners, COLSxROWS "
                   "(default: the preset's)")
    p.add_argument('--square', type=float, metavar='METRES', help='square size in metres')
    p.add_argument('--marker', type=float, metavar='METRES',
                   help='a ChArUco board with markers this large, metres (default: a '
                   'checkerboard)')
    p.add_argument('--aruco-dict', metavar='NAME', help='the ChArUco markers\' dictionary '
                   '(default 4x4_50)')
    p.add_argument('--tag-spacing', type=float, metavar='RATIO',
                   help='an AprilGrid (Kalibr\'s) of --board COLSxROWS tags of side --square, '
                   'this share of a tag apart (whole bits of a tag: 0.3, 0.2, ...)')
    p.add_argument('--charuco-legacy', action='store_true', default=None,
                   help='with --marker: the ChArUco board in OpenCV\'s layout before 4.6')
    p.add_argument('--seconds', type=float, default=12.0)
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--type', choices=('dvs', 'packet'), default='dvs',
                   help='dvs_msgs/EventArray or event_camera_msgs/EventPacket')
    from .io.codecs import ENCODINGS
    p.add_argument('--encoding', default='libcaer_cmp', choices=ENCODINGS,
                   help='payload encoding of EventPacket messages')
    p.add_argument('--topic', default='/dvs/events')
    p.add_argument('--storage', choices=('sqlite3', 'mcap'), default='sqlite3')
    p.add_argument('--rate', type=float, default=30.0, help='messages per second')
    p.add_argument('--force', action='store_true', help='overwrite an existing bag')

    p = sub.add_parser('play', help='publish recordings over ROS 2 in real time',
                       description='Publish the event messages of bags with their recorded '
                       'timing (what ros2 bag play would do), re-stamped to the current time; '
                       'other recordings as dvs_msgs/EventArray messages. Several inputs play '
                       'one after the other, --gap apart.')
    p.add_argument('inputs', type=Path, nargs='+', metavar='INPUT', help=inputs_help)
    p.add_argument('--topic', action='append',
                   help='event topic of the bag (default: the only one); repeated: several '
                   'topics together, in the order they were recorded (a rig; its '
                   'sensor_msgs/Image topics too)')
    p.add_argument('--remap', metavar='TOPIC', help='publish on this topic instead')
    p.add_argument('--rate', type=_positive, default=1.0, help='speed factor (default 1.0)')
    p.add_argument('--keep-stamps', action='store_true',
                   help='publish the recorded times instead of shifting them to now')
    p.add_argument('--wait-subscriber', type=float, default=10.0, metavar='S',
                   help='wait up to S seconds for a subscriber before starting')
    p.add_argument('--gap', type=float, default=0.5, metavar='S',
                   help='seconds between two inputs (default 0.5)')
    p.add_argument('--message-rate', type=_positive, default=30.0, metavar='HZ',
                   help='messages per second made from recordings that are not bags')

    p = sub.add_parser('pattern', help='write a page that flashes a checkerboard, or a '
                       'ChArUco board or an AprilGrid to print',
                       description='Write a self-contained HTML page that shows a full-screen '
                       'checkerboard flashing at a chosen rate, for calibrating with '
                       '--target-motion flashing (or target_motion: flashing in the node); '
                       'with --board-type charuco or aprilgrid, an SVG of the board at true '
                       'size (print it at 100 %).')
    p.add_argument('--board', type=_board, default=(9, 6),
                   help='inner corners as COLSxROWS (default 9x6)')
    _board_type_options(p)
    p.add_argument('--square', type=float, default=0.03, metavar='METRES',
                   help='ChArUco: square size, AprilGrid: tag size, in metres (default 0.03)')
    p.add_argument('--rate', type=_flash_rate, default=30.0, metavar='HZ',
                   help='full on/off cycles per second (default 30: one frame on, one off '
                   'at 60 Hz); a window (window_s) must hold two cycles')
    p.add_argument('--flashing', action='store_true',
                   help='with --board-type charuco or aprilgrid: a page that flashes the '
                   "board's white (as the checkerboard's page), not an SVG to print")
    p.add_argument('-o', '--output', type=Path, default=None,
                   help='file to write (default: board.html, or board.svg for ChArUco, '
                   'aprilgrid.svg)')
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.debug else logging.INFO,
                        format='%(levelname)s %(name)s: %(message)s')
    from .runtime import keep_freed_memory
    keep_freed_memory()
    try:
        return {'calibrate': _calibrate, 'info': _info, 'simulate': _simulate,
                'play': _play, 'pattern': _pattern}[args.command](args)
    except Ibec3Error as err:
        print(f'ibec3 {args.command}: error: {err}', file=sys.stderr)
        return 2
    except OSError as err:   # an output that cannot be written (inputs raise Ibec3Error)
        if args.debug:
            raise
        print(f'ibec3 {args.command}: error: {err}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


# ----------------------------------------------------------------------------- calibrate


def _given(args, fields: dict[str, str]) -> dict:
    """{field: value} of the options given on the command line (``fields``: option ->
    field)."""
    return {name: getattr(args, option) for option, name in fields.items()
            if getattr(args, option, None)}


def _calibration_config(args):
    """The configuration file, with the command line's board, model and targets."""
    from .config import load_config
    overrides = _given(args, {'square': 'square_size_m', 'model': 'distortion_model',
                              'target_motion': 'target_motion', 'board_type': 'board_type',
                              'marker': 'marker_size_m', 'aruco_dict': 'aruco_dictionary',
                              'tag_spacing': 'tag_spacing', 'partial_boards': 'partial_boards',
                              'charuco_legacy': 'charuco_legacy'})
    if args.board:
        overrides['board_cols'], overrides['board_rows'] = args.board
    if args.target:
        overrides['target_file'] = str(args.target)
    if args.camera_name and len(args.camera_name) == 1:
        overrides['camera_name'] = args.camera_name[0]
    config = load_config(args.config, **overrides)
    if not config.target_file and (not args.board or not args.square):
        log.warning('using the board from the configuration: %s (set --board and --square)',
                    config.board_description)
    return config


def _progress_bar(args):
    """A tqdm bar on stderr (None with --no-progress or --json), and the progress
    callback of :func:`~ibec3_ros.offline.process_inputs` that moves it."""
    bar = None
    if not args.no_progress and not args.json:
        from tqdm import tqdm
        # No monitor thread: worker processes are forked later, and a process that forks
        # should not hold threads.
        tqdm.monitor_interval = 0
        from .io.recordings import recording_kind
        per_message = len(args.inputs) == 1 and recording_kind(args.inputs[0]) == 'rosbag2'
        bar = tqdm(unit='msg' if per_message else 'input', file=sys.stderr, dynamic_ncols=True,
                   desc='messages' if per_message else 'inputs')

    def progress(done, total, session):
        if bar is None:
            return
        if bar.total != total:
            bar.total = total
        bar.n = done
        if session is not None:
            bar.set_postfix(accepted=session.stats.windows_accepted, views=len(session.views),
                            refresh=False)
        bar.refresh()
    return bar, progress


def _calibrate(args) -> int:
    from .core.camera_info import CameraInfo, write_camera_info
    from .errors import CalibrationError
    from .offline import WorkerPool, calibrate_run, default_jobs, process_inputs
    from .results import ARCHIVE_NAME, calibration_summary, window_verdict, \
        write_calibration_data

    if args.rig or len(args.topic or []) > 1 or args.image_topic:
        return _calibrate_rig(args)
    if args.camera_name and len(args.camera_name) > 1:
        raise ArgumentError('several --camera-name for one camera (a rig needs --rig)')
    config = _calibration_config(args)
    bar, progress = _progress_bar(args)
    verdicts = None
    with WorkerPool(args.jobs or default_jobs()) as pool:
        try:
            run = process_inputs(args.inputs, config, topic=(args.topic or [None])[0],
                                 progress=progress,
                                 pool=pool, keep_results=args.verdicts)
        finally:
            if bar is not None:
                bar.close()
        if args.verdicts:
            results = run.session.take_results()
            t0_ns = results[0].t_ref_ns if results else 0
            verdicts = [window_verdict(r, t0_ns) for r in results]
            if not args.json:
                _print_verdicts(verdicts)
        try:
            calibrate_run(run, config, pool)
        except CalibrationError as err:
            return _calibration_failed(args, err, verdicts)
    result = run.result
    session = run.session
    info = CameraInfo.from_camera(result.camera, config.camera_name)
    path = write_camera_info(args.output or Path('camera.yaml'), info)
    names = ', '.join(p.name for p in args.inputs[:3]) + (
        f' and {len(args.inputs) - 3} more' if len(args.inputs) > 3 else '')
    title = f'{names}: {config.distortion_model}'
    report_path = None
    if args.report:
        from .report import write_report
        report_path = write_report(args.report, session.last_views, result,
                                   cols=config.corner_grid[0], title=title)
    summary = calibration_summary(session, result, session.last_views,
                                  inputs=run.inputs, topic=run.topic, type=run.msgtype)
    summary.update(output=str(path), report=str(report_path) if report_path else None,
                   seconds=run.seconds)
    if args.save:
        archive = write_calibration_data(args.save / ARCHIVE_NAME, session.last_views, result,
                                         info, summary, cols=config.corner_grid[0], title=title)
        summary['archive'] = str(archive)
    if verdicts is not None and args.json:
        summary['verdicts'] = verdicts
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        _print_calibration(summary, run, session.coverage())
    return 0


def _rig_inputs(args) -> list:
    """The cameras of a rig: one bag's event topics (the --topic ones in order, else
    every event topic), or one input each."""
    from .io.bag import IMAGE, bag_topics, open_bag
    from .io.decode import EVENT_MESSAGE_TYPES
    from .io.recordings import recording_kind
    from .offline_rig import RigInput
    topics = args.topic or []
    bags = {path: None for path in args.inputs if recording_kind(path) == 'rosbag2'}
    for path in bags:
        reader = open_bag(path)
        try:
            bags[path] = bag_topics(reader)
        finally:
            reader.close()
    frames = []
    for topic in args.image_topic or []:
        path = next((p for p, listed in bags.items()
                     if (topic, IMAGE) in {(t.name, t.msgtype) for t in listed}), None)
        if path is None:
            raise ArgumentError(f'no bag input has a {IMAGE} topic {topic}')
        frames.append(RigInput(path, topic, images=True))
    if len(args.inputs) == 1:
        path = args.inputs[0]
        if path not in bags:
            raise ArgumentError(f'a rig from one input needs a bag with an event topic per '
                                f'camera; {path} is not a bag (give one recording per camera)')
        if not topics:
            topics = [t.name for t in bags[path] if t.msgtype in EVENT_MESSAGE_TYPES]
        return [RigInput(path, topic) for topic in topics] + frames
    if len(topics) > 1 and len(topics) != len(args.inputs):
        raise ArgumentError(f'{len(topics)} topics for {len(args.inputs)} inputs: give one '
                            'topic for all, or one per input')
    return [RigInput(path, topics[k] if len(topics) > 1 else (topics or [None])[0])
            for k, path in enumerate(args.inputs)] + frames


def _calibrate_rig(args) -> int:
    """``ibec3 calibrate --rig``: every camera's YAML, camchain.yaml and a summary."""
    from .errors import CalibrationError
    from .offline import WorkerPool, default_jobs
    from .offline_rig import calibrate_rig_run, process_rig
    from .report import write_report
    from .results import (ARCHIVE_NAME, calibration_summary, rig_camera_infos, rig_pairs,
                          rig_values, stereo_pair, write_calibration_data, write_rig_files)

    if args.verdicts:
        raise ArgumentError("-v prints one camera's windows: calibrate a rig's camera alone "
                            '(--topic) to see them')
    config = _calibration_config(args)
    inputs = _rig_inputs(args)
    out_dir = args.output or Path('rig')
    if out_dir.suffix in ('.yaml', '.yml'):
        raise ArgumentError(f'-o {out_dir}: a rig writes a folder (one YAML per camera and '
                            'camchain.yaml)')
    bar, progress = _progress_bar(args)

    def rig_progress(camera, done, total, session):
        progress(camera * total + done, len(inputs) * total, session)
    with WorkerPool(args.jobs or default_jobs()) as pool:
        try:
            run = process_rig(inputs, config, names=args.camera_name, pool=pool,
                              progress=rig_progress)
        finally:
            if bar is not None:
                bar.close()
        try:
            calibrate_rig_run(run, config, pool)
        except CalibrationError as err:
            return _calibration_failed(args, err, None)
    rig = run.rig
    infos = rig_camera_infos(rig, run.names)
    sources = [item.topic or str(item.path) for item in inputs]
    files = write_rig_files([out_dir / f'{info.camera_name}.yaml' for info in infos], infos,
                            rig, run.names, sources)
    cameras = []
    for k, (cam_run, info, path) in enumerate(zip(run.runs, infos, files.paths)):
        summary = calibration_summary(cam_run.session, cam_run.result, cam_run.session.last_views,
                                      inputs=cam_run.inputs, topic=cam_run.topic,
                                      type=cam_run.msgtype)
        summary.update(name=info.camera_name, output=str(path), rig=rig_values(rig, k))
        title = f'{info.camera_name}: {cam_run.result.camera.model}'
        if args.report:
            report = args.report.with_name(f'{args.report.stem}_{info.camera_name}'
                                           f'{args.report.suffix or ".png"}')
            summary['report'] = str(write_report(report, cam_run.session.last_views,
                                                 cam_run.result, cols=config.corner_grid[0],
                                                 title=title))
        if args.save:
            summary['archive'] = str(write_calibration_data(
                args.save / info.camera_name / ARCHIVE_NAME, cam_run.session.last_views,
                cam_run.result, info, summary, cols=config.corner_grid[0], title=title))
        cameras.append(summary)
    pairs = rig_pairs(rig, run.names)
    if args.report and stereo_pair(rig):
        name = f'{run.names[0]}-{run.names[1]}'
        pairs[name]['rectified'] = str(_rectified_report(
            args.report.with_name(f'{args.report.stem}_{name}_rectified.png'), run, infos,
            pairs[name]))
    summary = {'cameras': cameras, 'pairs': pairs,
               'instants': len(rig.instants), 'instants_shared': len(run.shared_instants),
               'instants_dropped': len(rig.instants_dropped), 'unrefined': run.unrefined,
               'time_offsets_estimated': config.estimate_time_offset,
               'camchain': files.camchain, 'camchain_note': files.camchain_note,
               'rig_yaml': files.rig_yaml,
               'seconds': run.seconds}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        _print_rig(summary)
    return 0


def _rectified_report(path: Path, run, infos, pair: dict, most: int = 4) -> Path:
    """The first pair's IWEs at up to ``most`` of the instants the rig was fitted from,
    rectified by their camera_info's R and P, side by side (report.write_rectified_pairs)."""
    import numpy as np

    from .report import write_rectified_pairs
    rig = run.rig
    by_index = [{r.index: r for r in results} for results in run.accepted[:2]]
    corners = {(o.camera, o.instant): o.corners for o in rig.observations if o.camera < 2}
    shared = [i for i in rig.instants if all(i in b and b[i].iwe is not None for b in by_index)]
    picked = [shared[int(k)] for k in np.linspace(0, len(shared) - 1, min(most, len(shared)))]
    pairs = [(by_index[0][i].iwe, by_index[1][i].iwe, corners.get((0, i)), corners.get((1, i)))
             for i in picked]
    title = (f'{run.names[0]} | {run.names[1]} rectified (R, P of their camera_info): '
             f'epipolar error median {pair["epipolar_median_px"]:.3f} px, p95 '
             f'{pair["epipolar_p95_px"]:.3f} px over {pair["corners"]} corners')
    return write_rectified_pairs(path, pairs, rig.cameras[:2],
                                 (infos[0].R, infos[1].R, infos[0].P, infos[1].P), title=title)


def _print_rig(summary: dict) -> None:
    """The human-readable summary of a rig (``--json`` prints ``summary``)."""
    for cam in summary['cameras']:
        rig = cam['rig']
        line = (f'{cam["name"]}: {cam["views"]} views, RMS {cam["rms_px"]:.3f} px, '
                f'fx {cam["fx"]:.2f} fy {cam["fy"]:.2f} cx {cam["cx"]:.2f} cy {cam["cy"]:.2f}')
        print(line)
        if rig['baseline_m'] > 0:
            sr, st = max(rig['std_rotation_deg']), max(rig['std_translation_m'])
            print(f'  from {summary["cameras"][0]["name"]}: baseline {rig["baseline_m"]:.4f} m, '
                  f'rotation {rig["rotation_deg"]:.3f} deg (± {sr:.3f}), t ' +
                  ' '.join(f'{v:.4f}' for v in rig['t_cn_c0_m']) + f' m (± {1e3 * st:.2f} mm), '
                  f'clock offset {1e3 * rig["time_offset_s"]:.3f} ms '
                  f'(± {1e3 * rig["std_time_offset_s"]:.3f}), rig RMS {rig["rms_px"]:.3f} px')
    for name, pair in summary['pairs'].items():
        if pair['corners']:
            print(f'{name}: epipolar error after rectification, median '
                  f'{pair["epipolar_median_px"]:.3f} px, p95 {pair["epipolar_p95_px"]:.3f} px '
                  f'({pair["corners"]} corners)')
    print(f'{summary["instants"]} instants seen by the first camera and another '
          f'({summary["instants_dropped"]} dropped as outliers) in {summary["seconds"]:.1f} s')
    if summary['camchain_note']:
        print(f'warning: {summary["camchain_note"]}')
    written = [c[key] for c in summary['cameras'] for key in ('output', 'report', 'archive')
               if c.get(key)] + ([summary['camchain']] if summary['camchain'] else []) \
        + [summary['rig_yaml']]
    print('wrote ' + ', '.join(written))


def _print_calibration(summary: dict, run, coverage) -> None:
    """The human-readable summary of a calibration (``--json`` prints ``summary``)."""
    result = run.result
    cam = result.camera
    s = result.std
    print(f'{summary["windows"]} windows, {summary["accepted"]} accepted, '
          f'{summary["views"]} views kept, {summary["views_used"]} used '
          f'({summary["views_dropped"]} outliers dropped) in {run.seconds:.1f} s')
    if summary['flicker']['windows']:
        print(f'lamp flicker in {summary["flicker"]["windows"]} windows: '
              f'{summary["flicker"]["events_removed"]} events removed')
    if summary['partial_views'] and run.session.config.marker_board is not None:
        print(f'{summary["partial_views"]} views of part of the board, placed on it by their '
              f'markers ({summary["partial_windows"]} windows accepted so)')
    elif summary['partial_views']:
        print(f'{summary["partial_views"]} views of part of the board (partial_boards; '
              f'{summary["partial_windows"]} windows accepted so, '
              f'{summary["partial_placed"]} of them placed on the board by the window before)')
    if summary['leading_event_windows']:
        print(f'{summary["leading_event_windows"]} windows accepted on their leading events '
              '(burst_retry_gap_s)')
    for item in run.inputs:
        for note in item.get('damage', []) + ([item['read_error']] if item.get('read_error')
                                              else []):
            print(f'warning: {item["path"]}: {note}')
        dropped = item.get('dropped_events')
        if dropped:
            print(f'warning: {item["path"]}: events left out: ' +
                  ', '.join(f'{n} {reason}' for reason, n in dropped.items()))
    if not coverage.ready:
        print(f'warning: coverage incomplete: {coverage.missing}')
    print(f'RMS reprojection error {result.rms_px:.3f} px')
    print(f'fx {cam.fx:.2f} ± {s.get("fx", 0):.2f}   fy {cam.fy:.2f} ± {s.get("fy", 0):.2f}')
    print(f'cx {cam.cx:.2f} ± {s.get("cx", 0):.2f}   cy {cam.cy:.2f} ± {s.get("cy", 0):.2f}')
    print(f'{cam.model} ' + ' '.join(f'{d:.5f}' for d in cam.D))
    print(f'model: {result.model_note()}')
    written = [summary['output']] + [summary[k] for k in ('report', 'archive') if summary.get(k)]
    print('wrote ' + ', '.join(written))


def _print_verdicts(verdicts: list[dict]) -> None:
    for k, v in enumerate(verdicts):
        speed = ('-' if v['velocity_px_s'] is None else
                 f'{math.hypot(*v["velocity_px_s"]):7.0f} px/s')
        edge = '-' if v['edge_width_px'] is None else f'{v["edge_width_px"]:.2f} px'
        print(f'window {k:4d}  t {v["t_s"]:7.3f} s  {v["events"]:8d} events  '
              f'speed {speed:>12}  edge {edge:>8}  {v["verdict"]}')


def _calibration_failed(args, err, verdicts) -> int:
    """Why calibration failed, with the counts and what to do: a JSON object with
    ``--json``; exit code 2."""
    details = err.details
    if args.json:
        out = {'error': str(err), 'inputs': [str(p) for p in args.inputs], **details}
        if verdicts is not None:
            out['verdicts'] = verdicts
        print(json.dumps(out, indent=2))
        return 2
    print(f'ibec3 calibrate: error: {err}', file=sys.stderr)
    if details:
        rejected = ', '.join(f'{n} {reason}' for reason, n in sorted(
            details.get('rejections', {}).items(), key=lambda kv: -kv[1])) or 'none'
        print(f'  {details.get("windows", 0)} windows: {details.get("accepted", 0)} accepted, '
              f'{details.get("views", 0)} views kept; rejected: {rejected}', file=sys.stderr)
        for hint in details.get('hints', []):
            print(f'  hint: {hint}', file=sys.stderr)
    return 2


# ----------------------------------------------------------------------------- info


def _info(args) -> int:
    """Counts of every input; exit 0, 1 (a bag without an event topic) or 2 (an input that
    could not be read to its end). JSON: ``{"inputs": [...]}``, one object per input."""
    from .io.recordings import recording_kind, summarize_recording
    reports, code = [], 0
    for path in args.inputs:
        kind = recording_kind(path)
        if kind == 'rosbag2':
            report, status = _bag_info(path)
        else:
            summary = summarize_recording(path)
            # A file that ends in a cut record could not be read to its end.
            report, status = {'path': str(path), **summary.as_dict()}, \
                2 if summary.report.cut else 0
        reports.append(report)
        code = max(code, status)
        if not args.json:
            _print_info(report)
    if args.json:
        print(json.dumps({'inputs': reports}, indent=2))
    return code


def _bag_info(path: Path) -> tuple[dict, int]:
    from .io.bag import bag_topics, open_bag, summarize_topic
    from .io.decode import EVENT_MESSAGE_TYPES
    reader = open_bag(path)
    try:
        topics = bag_topics(reader)
        events = [t for t in topics if t.msgtype in EVENT_MESSAGE_TYPES]
        summaries = [summarize_topic(reader, t) for t in events]
    finally:
        reader.close()
    report = {'path': str(path), 'kind': 'rosbag2',
              'topics': [{'name': t.name, 'type': t.msgtype, 'count': t.count} for t in topics],
              'event_topics': [s.as_dict() for s in summaries]}
    if not events:
        return report, 1
    return report, 2 if any(s.read_error for s in summaries) else 0


def _print_info(report: dict) -> None:
    if report['kind'] != 'rosbag2':
        print(f'{report["path"]}  [{report["description"]}]')
        print(f'  events          {report["events"]}  (ON {report["on_events"]}, OFF '
              f'{report["events"] - report["on_events"]})')
        print(f'  sensor          {report["width"]}x{report["height"]}')
        print(f'  duration        {report["duration_s"]:.3f} s' + (
            f' (and {report["time_jumps"]} jumps of the clock, {report["jumped_s"]:.3g} s, '
            'left out)' if report.get('time_jumps') else ''))
        print(f'  event rate      {report["event_rate_hz"] / 1e6:.3f} Mev/s')
        for reason, n in report.get('dropped_events', {}).items():
            print(f'  left out        {n} events: {reason.replace("_", " ")}')
        for note in report.get('damage', []):
            print(f'  damage          {note}')
        return
    if not report['event_topics']:
        listing = ', '.join(f'{t["name"]} [{t["type"]}]' for t in report['topics']) or 'none'
        print(f'no event topic in {report["path"]}; topics: {listing}', file=sys.stderr)
        return
    for s in report['event_topics']:
        trig = ', '.join(f'edge {k}: {v}' for k, v in s['triggers'].items()) or 'none'
        print(f'{s["topic"]}  [{s["msgtype"]}]')
        print(f'  encoding        {", ".join(s["encodings"]) or "-"}')
        print(f'  packets         {s["packets"]}')
        print(f'  events          {s["events"]}  (ON {s["on_events"]}, OFF {s["off_events"]})')
        print(f'  triggers        {trig}')
        print(f'  sensor          {s["width"]}x{s["height"]}')
        print(f'  duration        {s["duration_s"]:.3f} s')
        print(f'  event rate      {s["event_rate_hz"] / 1e6:.3f} Mev/s')
        print(f'  lost packets    {s["lost_packets"]}' + (
            f' (and {s["seq_resets"]} restarts of seq)' if s['seq_resets'] else ''))
        if s['size_changes']:
            print(f'  size changes    {s["size_changes"]} (now {s["width"]}x{s["height"]})')
        dropped = s['dropped_events']
        if s['bad_messages'] or dropped or s['unknown_words']:
            problems = [f'{s["bad_messages"]} bad messages'] + [
                f'{n} events dropped ({reason.replace("_", " ")})'
                for reason, n in dropped.items()] + [f'{s["unknown_words"]} unknown words']
            print(f'  problems        {", ".join(problems)}')
            for reason, n in sorted(s['errors'].items(), key=lambda kv: -kv[1])[:5]:
                print(f'    {n:6d} x {reason}')
        if s['read_error']:
            print(f'  error           {s["read_error"]}')


# ----------------------------------------------------------------------------- simulate


def _simulated_board(args) -> dict:
    """The board fields ``ibec3 simulate``'s options change (checked as a ChArUco board
    or an AprilGrid would be)."""
    board = _given(args, {'square': 'square_size_m', 'marker': 'marker_size_m',
                          'aruco_dict': 'aruco_dictionary', 'tag_spacing': 'tag_spacing',
                          'charuco_legacy': 'charuco_legacy'})
    if args.board:
        board['cols'], board['rows'] = args.board
    if args.rig and board:
        raise ArgumentError('--board, --square, --marker, --aruco-dict and --tag-spacing are '
                            'for one camera (a rig preset has its own board)')
    if args.marker and args.tag_spacing:
        raise ArgumentError('--marker (ChArUco) or --tag-spacing (AprilGrid), not both')
    from .sim import BoardSpec
    try:
        replace(BoardSpec(), **board).charuco
    except ValueError as err:
        raise ArgumentError(str(err)) from None
    return board


def _simulate(args) -> int:
    board = _simulated_board(args)
    from tqdm import tqdm
    bar = tqdm(total=100, unit='%', file=sys.stderr, desc='simulating', dynamic_ncols=True)

    def progress(fraction):
        bar.n = int(100 * fraction)
        bar.refresh()
    try:
        if args.rig:
            from .sim.bags import simulate_rig_to_bag
            out, results = simulate_rig_to_bag(
                args.output, rig=args.rig, seconds=args.seconds, seed=args.seed,
                sensor=args.sensor, msgtype=args.type, encoding=args.encoding,
                storage=args.storage, rate_hz=args.rate, clock_offset_s=args.clock_offset,
                overwrite=args.force, progress=progress)
            print(f'wrote {out}: ' + ', '.join(f'{len(r.events)} events' for r in results)
                  + f' over {args.seconds:.1f} s, ground truth in {out}/ground_truth_*.yaml')
            return 0
        from .sim.bags import simulate_to_bag
        out, result = simulate_to_bag(args.output, preset=args.preset, seconds=args.seconds,
                                      seed=args.seed, sensor=args.sensor, msgtype=args.type,
                                      encoding=args.encoding,
                                      topic=args.topic, storage=args.storage,
                                      rate_hz=args.rate, overwrite=args.force,
                                      progress=progress, board=board)
    finally:
        bar.close()
    ev = result.events
    print(f'wrote {out}: {len(ev)} events over {args.seconds:.1f} s '
          f'({len(ev) / args.seconds / 1e6:.2f} Mev/s), ground truth in '
          f'{out / "ground_truth.yaml"}')
    return 0


# ----------------------------------------------------------------------------- play


def _play(args) -> int:
    from .player import play_inputs
    return play_inputs(args.inputs, topics=args.topic, remap=args.remap, rate=args.rate,
                       keep_stamps=args.keep_stamps, wait_subscriber_s=args.wait_subscriber,
                       gap_s=args.gap, message_rate_hz=args.message_rate)


# ----------------------------------------------------------------------------- pattern


def _pattern(args) -> int:
    from .pattern import write_board_svg, write_pattern
    cols, rows = args.board
    markers = None
    try:
        if args.board_type == 'aprilgrid':
            from .core.markers import AprilGridSpec
            markers = AprilGridSpec(cols, rows, args.square, args.tag_spacing or 0.3)
            about = (f'an AprilGrid of {cols}x{rows} tags (36h11) of {args.square * 1e3:g} mm, '
                     f'spacing {markers.tag_spacing:g}')
            unit, flags = 'tag', (f'--board-type aprilgrid --tag-spacing {markers.tag_spacing:g} '
                                  '(Kalibr: tagCols, tagRows, tagSize, tagSpacing)')
        elif args.board_type == 'charuco':
            from .core.markers import CharucoSpec
            markers = CharucoSpec(cols, rows, args.square, args.marker or 0.75 * args.square,
                                  args.aruco_dict or '4x4_50', bool(args.charuco_legacy))
            ratio = markers.marker_size_m / args.square
            about = (f'a ChArUco board of {cols + 1}x{rows + 1} squares of '
                     f'{args.square * 1e3:g} mm, markers {markers.marker_size_m * 1e3:g} mm '
                     f'({markers.dictionary})')
            unit = 'square'
            flags = (f'--board-type charuco --aruco-dict {markers.dictionary} --marker '
                     + (f'{markers.marker_size_m:g}' if not args.flashing else
                        f'{ratio:g} x the square')
                     + (' --charuco-legacy' if markers.legacy else ''))
    except ValueError as err:
        raise ArgumentError(str(err)) from None
    if markers is not None and not args.flashing:
        default = 'aprilgrid.svg' if args.board_type == 'aprilgrid' else 'board.svg'
        path = write_board_svg(args.output or Path(default), markers)
        print(f'wrote {path}: {about}; print it at 100 %, measure a {unit}, and calibrate with '
              f'--board {cols}x{rows} --square {args.square:g} {flags}')
        return 0
    if markers is None and (args.marker or args.aruco_dict or args.tag_spacing
                            or args.charuco_legacy):
        raise ArgumentError('--marker, --aruco-dict and --charuco-legacy are for --board-type '
                            'charuco, --tag-spacing for aprilgrid')
    path = write_pattern(args.output or Path('board.html'), cols=cols, rows=rows,
                         rate_hz=args.rate, markers=markers)
    if markers is not None:
        print(f'wrote {path}: {about} as drawn, its white flashing at {args.rate:g} Hz; open '
              f'it full screen, measure a {unit} on the screen and calibrate with --board '
              f'{cols}x{rows} --square <that, metres> {flags}')
    else:
        print(f'wrote {path}: {cols}x{rows} inner corners ({cols + 1}x{rows + 1} squares) '
              f'flashing at {args.rate:g} Hz; open it full screen, measure one square and '
              'give that size as --square (metres)')
    return 0


if __name__ == '__main__':
    # As the console script does (numpy is not imported yet: the heavy imports are lazy).
    from .runtime import single_threaded_blas
    single_threaded_blas()
    sys.exit(main())
