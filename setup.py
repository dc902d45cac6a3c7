"""ament_python setup for gauge_ros (also a plain pip/editable install)."""

from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = 'gauge_ros'
HERE = Path(__file__).parent


def tree(folder):
    """data_files entries installing ``folder`` under share/gauge_ros/, keeping sub-folders."""
    entries = {}
    for path in sorted((HERE / folder).rglob('*')):
        if path.is_file() and '__pycache__' not in path.parts:
            rel = path.relative_to(HERE)
            entries.setdefault(str(Path('share', PACKAGE, rel.parent)), []).append(str(rel))
    return list(entries.items())


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, PACKAGE + '.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        *tree('config'),
        *tree('launch_scripts'),
        *tree('launch'),
    ],
    package_data={PACKAGE: ['py.typed']},
    install_requires=['numpy', 'scipy', 'pyyaml', 'matplotlib', 'pin', 'numba', 'mujoco', 'mcap'],
    zip_safe=True,
    maintainer='gauge_ros developers',
    maintainer_email='dev@gauge-ros.invalid',
    description='Gauge theory of shape dynamics for free-floating robots (ROS 2).',
    license='Apache-2.0',
    python_requires='>=3.10',
    entry_points={
        'console_scripts': [
            'gauge-ros = gauge_ros.cli:main',
            # one per node, as `ros2 run gauge_ros <name>` finds them in lib/gauge_ros
            # (gauge_ros.nodes.launch_table.NODES lists the same names)
            'gauge_node = gauge_ros.nodes.gauge_node:main',
            'shape_estimator = gauge_ros.nodes.shape_estimator:main',
            'planner = gauge_ros.nodes.planner:main',
            'sim_node = gauge_ros.nodes.sim_node:main',
            'logger = gauge_ros.nodes.logger:main',
        ],
    },
)
