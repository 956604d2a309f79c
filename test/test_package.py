"""The package as ROS tools see it: package.xml declares what the code imports, the
launch file is installed and valid, and ``colcon build`` / ``colcon test`` work in a
workspace (the console scripts under lib/ibec3_ros, found as ``ros2 run`` finds them)."""

import ast
import os
from pathlib import Path
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from conftest import ROOT

# Python module -> its rosdep key, where the two differ.
ROSDEP_KEYS = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'cv2': 'python3-opencv',
               'yaml': 'python3-yaml', 'matplotlib': 'python3-matplotlib',
               'tqdm': 'python3-tqdm', 'pytest': 'python3-pytest',
               'hypothesis': 'python3-hypothesis', 'h5py': 'python3-h5py'}
# Built from msg/ of this repository where the install lacks it (no Jazzy release).
NOT_RELEASED = {'dvs_msgs'}


def imported_modules(paths) -> set[str]:
    names = set()
    for path in paths:
        for node in ast.walk(ast.parse(Path(path).read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(alias.name.split('.')[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split('.')[0])
    return names - set(sys.stdlib_module_names) - {'ibec3_ros', '__future__'}


def declared(*tags) -> set[str]:
    root = ET.parse(ROOT / 'package.xml').getroot()
    return {e.text.strip() for tag in tags for e in root.iter(tag)}


def test_package_xml_declares_every_import():
    run_time = imported_modules([*ROOT.glob('ibec3_ros/**/*.py'), *ROOT.glob('launch/*.py')])
    missing = {ROSDEP_KEYS.get(m, m) for m in run_time - NOT_RELEASED} - declared(
        'depend', 'exec_depend')
    assert not missing, f'package.xml lacks exec_depend on {sorted(missing)}'
    # The tests' own modules, and the repository's benchmarks (tested where it is there).
    local = {path.stem for path in ROOT.glob('test/**/*.py')} | {'benchmarks'}
    test_time = imported_modules(ROOT.glob('test/**/*.py')) - local
    missing = {ROSDEP_KEYS.get(m, m) for m in test_time - run_time - NOT_RELEASED} - declared(
        'depend', 'exec_depend', 'test_depend')
    assert not missing, f'package.xml lacks test_depend on {sorted(missing)}'


def test_launch_file_is_valid_and_installed():
    source = ROOT / 'launch' / 'ibec3.launch.py'
    tree = ast.parse(source.read_text(), str(source))
    functions = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in functions
    setup = (ROOT / 'setup.py').read_text()
    assert "'/launch', glob('launch/*.launch.py')" in setup


def test_launch_description_declares_its_arguments():
    # launch.actions, not launch: this repository's launch/ folder imports as a namespace.
    pytest.importorskip('launch.actions', reason='the launch package is not installed here '
                        '(no PyPI wheel of ROS 2 launch); it is tested where it is')
    pytest.importorskip('launch_ros.actions', reason='launch_ros is not installed here')
    import importlib.util
    from launch import LaunchContext
    from launch.actions import DeclareLaunchArgument
    spec = importlib.util.spec_from_file_location('ibec3_launch',
                                                  ROOT / 'launch' / 'ibec3.launch.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    arguments = {a.name for a in description.entities if isinstance(a, DeclareLaunchArgument)}
    assert arguments == {'params_file', 'event_topic', 'namespace'}
    context = LaunchContext()
    for entity in description.entities:
        entity.visit(context)
    opaque = description.entities[-1]
    context.launch_configurations.update(params_file=str(ROOT / 'config' / 'ibec3.yaml'),
                                         event_topic='/cam/events', namespace='cam')
    (node,) = opaque.execute(context)
    assert ('/dvs/events', '/cam/events') in [tuple(r) for r in node._Node__remappings]


colcon = shutil.which('colcon', path=str(Path(sys.executable).parent) + os.pathsep
                      + os.environ.get('PATH', ''))


@pytest.mark.skipif(colcon is None, reason='colcon is not installed')
def test_colcon_build_and_test_in_a_workspace(tmp_path):
    """The package built by colcon (C extensions, data files, scripts under lib/) runs
    from its install space, and colcon test runs its tests there."""
    src = tmp_path / 'ws' / 'src' / 'ibec3_ros'
    files = subprocess.run(['git', 'ls-files', '-co', '--exclude-standard'], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.split()
    for name in files:
        if (ROOT / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, src / name)
    ws = tmp_path / 'ws'
    env = {**os.environ, 'PATH': f'{Path(sys.executable).parent}{os.pathsep}{os.environ["PATH"]}',
           'COLCON_HOME': str(tmp_path / 'colcon_home'), 'COLCON_LOG_PATH': str(ws / 'log')}
    env.pop('PYTHONPATH', None)
    build = subprocess.run([colcon, 'build', '--packages-select', 'ibec3_ros'], cwd=ws,
                           env=env, capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    prefix = ws / 'install' / 'ibec3_ros'
    for rel in ('lib/ibec3_ros/ibec3_node', 'lib/ibec3_ros/ibec3',
                'share/ibec3_ros/package.xml', 'share/ibec3_ros/config/ibec3.yaml',
                'share/ibec3_ros/launch/ibec3.launch.py',
                'share/ament_index/resource_index/packages/ibec3_ros'):
        assert (prefix / rel).is_file(), rel
    site = next(prefix.glob('lib/python3*/site-packages'))
    assert list(site.glob('ibec3_ros/io/_native*.so')) and list(
        site.glob('ibec3_ros/core/_kernels*.so'))
    # As a sourced workspace would: the install first on the index and on the path.
    installed = {**env, 'AMENT_PREFIX_PATH': f'{prefix}{os.pathsep}'
                 f'{env.get("AMENT_PREFIX_PATH", sys.prefix)}', 'PYTHONPATH': str(site)}
    probe = subprocess.run([sys.executable, '-c', 'import ibec3_ros, ibec3_ros.resources as r; '
                            'print(ibec3_ros.__file__); print(r.share_dir()); '
                            'print(r.executable("ibec3_node"))'],
                           env=installed, cwd=tmp_path, capture_output=True, text=True,
                           timeout=60)
    assert probe.returncode == 0, probe.stderr
    module, share, node = probe.stdout.split()
    assert module.startswith(str(site)) and share == str(prefix / 'share' / 'ibec3_ros')
    assert node == str(prefix / 'lib' / 'ibec3_ros' / 'ibec3_node')
    version = subprocess.run([str(prefix / 'lib' / 'ibec3_ros' / 'ibec3'), '--version'],
                             env=installed, capture_output=True, text=True, timeout=60)
    assert version.returncode == 0 and 'ibec3_ros' in version.stdout, version.stderr
    bad = subprocess.run([node, '--ros-args', '-p', 'window_s:=-1.0'], env=installed,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and 'window_s' in bad.stderr
    tested = subprocess.run([colcon, 'test', '--packages-select', 'ibec3_ros',
                             '--pytest-args', '-k', 'test_config', '-p', 'no:cacheprovider'],
                            cwd=ws, env=installed, capture_output=True, text=True, timeout=600)
    assert tested.returncode == 0, tested.stdout[-3000:] + tested.stderr[-3000:]
    result = subprocess.run([colcon, 'test-result', '--all'], cwd=ws, env=installed,
                            capture_output=True, text=True, timeout=60)
    assert ' 0 errors, 0 failures' in result.stdout and 'Summary: 0 tests' not in result.stdout
