"""Packaging for flexlink_ros (ament_python).

Installs the same prefix layout with ``pip install .`` and with colcon, so that
``ament_index_python`` and ``ros2 run flexlink_ros <node>`` find the package
once AMENT_PREFIX_PATH contains the prefix.
"""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'flexlink_ros'
NODES = ('plant', 'servo', 'player', 'optimizer', 'recorder', 'bringup')

setup(
    name=PACKAGE,
    version='0.1.0',
    description='Simulated UNM single flexible link testbed',
    license='Apache-2.0',
    python_requires='>=3.11',
    packages=find_packages(exclude=['test']),
    include_package_data=False,
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', sorted(glob('config/*.yaml'))),
        (f'share/{PACKAGE}/launch', sorted(glob('launch/*.py'))),
        # the standard 2 s optimized slew the experiment design scores among its comparisons
        (f'share/{PACKAGE}/designs', ['bags/designs/high_fidelity_90deg_2s.json']),
        # pip ignores setup.cfg's install_scripts, so console scripts land in
        # <prefix>/bin; these shims give `ros2 run` its lib/<package>/<exe>.
        (f'lib/{PACKAGE}', [f'scripts/ros2run/{node}' for node in NODES]),
    ],
    install_requires=[
        'numpy',
        'scipy',
        'pyyaml',
        'rosbags',
        'mcap',
        'mcap-ros2-support',
        'matplotlib',
        'numba',  # the compiled simulation kernel (flexlink_ros/simulation/kernel.py)
    ],
    extras_require={'test': ['pytest', 'hypothesis', 'pytest-rerunfailures', 'pytest-xdist', 'pyflakes']},
    zip_safe=True,
    entry_points={
        'console_scripts': [
            'flexlink = flexlink_ros.cli.main:main',
            'flexlink-plant = flexlink_ros.nodes.plant:main',
            'flexlink-servo = flexlink_ros.nodes.servo:main',
            'flexlink-player = flexlink_ros.nodes.player:main',
            'flexlink-optimizer = flexlink_ros.nodes.optimizer:main',
            'flexlink-recorder = flexlink_ros.nodes.recorder:main',
            'flexlink-bringup = flexlink_ros.nodes.bringup:main',
        ],
    },
)
