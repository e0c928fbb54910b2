"""ament_python build of sesc_ros (colcon build) and pip install into a venv."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'sesc_ros'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    # the compiled kernels' sources: built on first use
    package_data={PACKAGE: ['py.typed', 'method/kernels/*.c', 'method/kernels/*.h']},
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', glob('config/*.yaml')),
        (f'share/{PACKAGE}/launch', glob('launch/*.py')),
        (f'share/{PACKAGE}/checkpoints', glob('checkpoints/*.pt')),
    ],
    install_requires=['setuptools'],
    zip_safe=False,  # the kernels' C sources are compiled from its installed path
    maintainer='sesc_ros developers',
    maintainer_email='dev@sesc-ros.org',
    description='Targetless multi-camera extrinsic self-calibration (SESC) for ROS 2.',
    license='Apache-2.0',
    python_requires='>=3.10',
    entry_points={
        'console_scripts': [
            'calibrator = sesc_ros.ros.main:main',
            'sesc = sesc_ros.cli:main',
        ],
    },
)
