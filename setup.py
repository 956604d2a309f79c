"""Setup for the ibec3_ros ament_python package."""

from glob import glob
import os

from setuptools import Extension, find_packages, setup

package_name = 'ibec3_ros'


def _native_extensions() -> list[Extension]:
    """The compiled kernels of the decoders and of the IWE (optional: without a C
    compiler the build goes on, and numpy does the same work more slowly)."""
    try:
        import numpy
    except ImportError:
        return []
    # The decoders: the module and the CDR parsing in native.c, one file per encoding.
    decoders = ['ibec3_ros/io/csrc/' + name + '.c'
                for name in ('native', 'libcaer_cmp', 'evt3', 'libcaer', 'mono')]
    sources = {'ibec3_ros.io._native': decoders,
               'ibec3_ros.core._kernels': ['ibec3_ros/core/_kernels.c']}
    return [Extension(name, sources=files, include_dirs=[numpy.get_include()],
                      depends=['ibec3_ros/io/csrc/native.h'],
                      extra_compile_args=['-O3', '-std=c99', '-Wall'], optional=True)
            for name, files in sources.items()]


def _msg_files(package: str) -> list[tuple[str, list[str]]]:
    """Install an interface package's sources under share/ibec3_ros/msg/<package>/."""
    base = os.path.join('msg', package)
    return [
        (os.path.join('share', package_name, base), [
            os.path.join(base, 'CMakeLists.txt'), os.path.join(base, 'package.xml')]),
        (os.path.join('share', package_name, base, 'msg'), glob(os.path.join(base, 'msg', '*.msg'))),
    ]


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'benchmarks']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        *_msg_files('dvs_msgs'),
        *_msg_files('event_camera_msgs'),
    ],
    ext_modules=_native_extensions(),
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='ibec3_ros maintainers',
    maintainer_email='ibec3@example.com',
    description='Event camera calibration from raw events and a waved checkerboard (IBEC3).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'ibec3_node = ibec3_ros.runtime:ibec3_node',
            'ibec3 = ibec3_ros.runtime:ibec3',
        ],
    },
)
