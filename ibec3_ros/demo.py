"""The README's first command: a whole live calibration on a simulated DAVIS346.

1. simulate a hand-waved checkerboard recording (cached after the first run);
2. start ``ibec3_node``, play the recording into it in real time, print its progress;
3. call ``/ibec3/calibrate`` like ``ros2 service call`` would, print the YAML and its
   error against the simulator's truth; stop everything.

DDS stays on loopback (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) on a random domain.
"""

from __future__ import annotations

import argparse
import atexit
import json
import os
from pathlib import Path
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time

from .resources import executable

ROOT = Path(__file__).resolve().parent.parent


def _env(domain: int, ros_home: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain),
               ROS_HOME=str(ros_home), ROS_LOG_DIR=str(ros_home / 'log'), PYTHONUNBUFFERED='1')
    return env


def _stop(proc: subprocess.Popen, timeout: float = 5.0) -> None:
    if proc.poll() is None:
        for sig, wait in ((signal.SIGINT, timeout), (signal.SIGKILL, 2.0)):
            proc.send_signal(sig)
            try:
                proc.wait(wait)
                return
            except subprocess.TimeoutExpired:
                continue


def _pump(proc: subprocess.Popen, prefix: str, lines: list[str]) -> None:
    for line in proc.stdout:
        lines.append(line.rstrip())
        if prefix and ('error' in line.lower() or 'warn' in line.lower()):
            print(f'  [{prefix}] {line.rstrip()}', flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='python -m ibec3_ros.demo', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seconds', type=float, default=14.0, help='length of the recording')
    parser.add_argument('--preset', default='davis346_paper')
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--rate', type=float, default=1.0,
                        help='replay speed (1: real time, as a camera sends)')
    parser.add_argument('--cache', type=Path, default=ROOT / '.cache' / 'demo')
    parser.add_argument('--output', type=Path, default=ROOT / 'demo_output')
    args = parser.parse_args(argv)

    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    domain = random.SystemRandom().randint(1, 100)
    ros_home = Path(tempfile.mkdtemp(prefix='ibec3-demo-'))
    atexit.register(shutil.rmtree, ros_home, ignore_errors=True)
    env = _env(domain, ros_home)
    os.environ.update({k: env[k] for k in ('ROS_DOMAIN_ID', 'ROS_HOME', 'ROS_LOG_DIR')})
    started = time.monotonic()

    from .sim.bags import simulate_to_bag
    from .core.camera import ray_error
    from .core.camera_info import read_camera_info
    from .sim import preset

    import hashlib
    spec_key = hashlib.sha1(repr(preset(args.preset, duration_s=args.seconds, seed=args.seed))
                            .encode()).hexdigest()[:10]
    bag = args.cache / f'{args.preset}_seed{args.seed}_{args.seconds:g}s_{spec_key}_packet'
    if not (bag / 'ground_truth.yaml').exists():
        print(f'[1/4] simulating {args.seconds:g} s of a hand-waved 8x6 checkerboard in front of '
              f'a DAVIS346 (first run only, about a minute) ...', flush=True)
        last = [0]

        def progress(fraction):
            pct = int(100 * fraction)
            if pct >= last[0] + 10:
                last[0] = pct
                print(f'      {pct}%', flush=True)
        # As a DAVIS346 through libcaer_driver: event_camera_msgs/EventPacket, libcaer_cmp.
        simulate_to_bag(bag, preset=args.preset, seconds=args.seconds, seed=args.seed,
                        sensor='ideal', msgtype='packet', encoding='libcaer_cmp',
                        topic='/event_camera/events', storage='sqlite3', rate_hz=30.0,
                        overwrite=True, progress=progress)
    else:
        print(f'[1/4] using the cached recording {bag}', flush=True)
    spec = preset(args.preset)
    args.output.mkdir(parents=True, exist_ok=True)
    yaml_path = args.output / 'davis346.yaml'

    print(f'[2/4] starting ibec3_node (ROS_DOMAIN_ID={domain}, DDS on loopback)', flush=True)
    node_cmd = [executable('ibec3_node'), '--ros-args',
                '-p', 'event_topic:=/event_camera/events', '-p', 'board_cols:=8',
                '-p', 'board_rows:=6',
                '-p', 'square_size_m:=0.03', '-p', 'camera_name:=davis346',
                '-p', f'camera_info_url:=file://{yaml_path.resolve()}']
    node = subprocess.Popen(node_cmd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    node_lines: list[str] = []
    threading.Thread(target=_pump, args=(node, 'node', node_lines), daemon=True).start()
    player = None
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from std_srvs.srv import Trigger
    rclpy.init()
    client_node = rclpy.create_node('ibec3_demo')
    status = {}

    def on_status(msg):
        for st in msg.status:
            status.clear()
            status.update({kv.key: kv.value for kv in st.values})
            status['message'] = st.message
    client_node.create_subscription(DiagnosticArray, '/ibec3/status', on_status, 10)
    try:
        deadline = time.monotonic() + 30
        while not status and time.monotonic() < deadline:
            rclpy.spin_once(client_node, timeout_sec=0.1)
        if not status:
            print('the node did not start:\n' + '\n'.join(node_lines[-30:]), file=sys.stderr)
            return 1
        speed = 'in real time' if args.rate == 1 else f'at {args.rate:g}x real time'
        print(f'[3/4] playing the recording into the node {speed}', flush=True)
        player = subprocess.Popen([sys.executable, '-m', 'ibec3_ros.cli', 'play', str(bag),
                                   '--rate', str(args.rate)],
                                  env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True, start_new_session=True)
        player_lines: list[str] = []
        threading.Thread(target=_pump, args=(player, 'play', player_lines), daemon=True).start()
        last_print = 0.0
        while player.poll() is None:
            rclpy.spin_once(client_node, timeout_sec=0.1)
            if time.monotonic() - last_print > 2.0 and status:
                last_print = time.monotonic()
                print(f'      {status.get("windows_processed", 0)} windows, '
                      f'{status.get("windows_accepted", 0)} accepted, '
                      f'{status.get("views_kept", 0)} views; coverage X '
                      f'{status.get("coverage.x", "0")} Y {status.get("coverage.y", "0")} Size '
                      f'{status.get("coverage.size", "0")} Skew '
                      f'{status.get("coverage.skew", "0")}', flush=True)
        # Let the node finish the windows it still holds.
        settle = time.monotonic() + 3.0
        while time.monotonic() < settle:
            rclpy.spin_once(client_node, timeout_sec=0.1)
        rejected = {k[len('rejected.'):]: v for k, v in status.items()
                    if k.startswith('rejected.')}
        print(f'      node: {status.get("windows_received", 0)} windows received, '
              f'{status.get("windows_dropped", 0)} dropped, '
              f'{status.get("windows_accepted", 0)} accepted, {status.get("views_kept", 0)} '
              f'views kept; median latency {status.get("latency_ms_median", "?")} ms', flush=True)
        print(f'      rejections: {rejected}', flush=True)
        print('[4/4] calling /ibec3/calibrate', flush=True)
        client = client_node.create_client(Trigger, '/ibec3/calibrate')
        client.wait_for_service(timeout_sec=10)
        future = client.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(client_node, future, timeout_sec=120)
        res = future.result()
        if res is None or not res.success:
            print(f'calibration failed: {None if res is None else res.message}',
                  file=sys.stderr)
            return 1
        print(f'      {res.message}', flush=True)
        print('\n' + yaml_path.read_text(), flush=True)
        estimate = read_camera_info(yaml_path).camera
        err = ray_error(spec.camera, estimate)
        truth = spec.camera
        print('error against the simulator\'s truth '
              f'(fx {truth.fx:.1f}, fy {truth.fy:.1f}, cx {truth.cx:.1f}, cy {truth.cy:.1f}):')
        print(f'  focal length     {err.focal_error_pct[0]:+.3f} % (fx), '
              f'{err.focal_error_pct[1]:+.3f} % (fy)')
        print(f'  principal point  {err.principal_point_error_px:.2f} px')
        print(f'  mean ray error   {err.mean_px:.3f} px over the whole image '
              f'(max {err.max_px:.3f} px)')
        print(json.dumps({'focal_error_pct': err.focal_error_pct.round(4).tolist(),
                          'principal_point_error_px': round(err.principal_point_error_px, 3),
                          'ray_error_px': round(err.mean_px, 4)}))
        print(f'done in {time.monotonic() - started:.0f} s; camera_info in {yaml_path}')
        return 0
    finally:
        if player is not None:
            _stop(player)
        _stop(node)
        client_node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
