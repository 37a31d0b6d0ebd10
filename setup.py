"""ament_python package of the calibration cell; `colcon build` and `pip install -e .` both use it."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'calib_rig'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(include=['calib_rig', 'calib_rig.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/config/plans', glob('config/plans/*.yaml')),
        ('share/' + package_name + '/config/sensors', glob('config/sensors/*.yaml')),
        ('share/' + package_name + '/config/truth', glob('config/truth/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Calibration cell software',
    maintainer_email='cell-software@calib-rig.example.com',
    description='Accelerometer calibration cell on ROS 2 Jazzy',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'calib_rig_cell = calib_rig.cell.runner:main',
            'calib_rig_imu_driver = calib_rig.nodes.imu_driver:main',
            'calib_rig_encoder = calib_rig.nodes.encoder:main',
            'calib_rig_reference_model = calib_rig.nodes.reference_model:main',
            'calib_rig_motor_command = calib_rig.nodes.motor_command:main',
            'calib_rig_estimator = calib_rig.nodes.estimator:main',
            'calib_rig_recorder = calib_rig.nodes.recorder:main',
            'calib_rig_player = calib_rig.nodes.player:main',
            'calib_rig_correction = calib_rig.nodes.correction:main',
            'calib_rig_gateway = calib_rig.nodes.gateway:main',
        ],
    },
)
