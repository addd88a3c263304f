"""ament_python package setup (layout of `ros2 pkg create --build-type ament_python`)."""

from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'tyre_soil_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'), sorted(glob('config/*.*'))),
        (os.path.join('share', package_name, 'config', 'vehicles'),
         sorted(glob('config/vehicles/*.yaml'))),
        (os.path.join('share', package_name, 'config', 'routes'),
         sorted(glob('config/routes/*.yaml'))),
        (os.path.join('share', package_name, 'launch'), glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='tyre_soil_ros maintainers',
    maintainer_email='maintainers@tyre-soil-ros.org',
    description='Adaptive tyre inflation on deformable soil (Emam et al. 2011) for ROS 2 Jazzy',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'simulator = tyre_soil_ros.entry:simulator',
            'estimator = tyre_soil_ros.entry:estimator',
            'controller = tyre_soil_ros.entry:controller',
            'planner = tyre_soil_ros.entry:planner',
            'bringup = tyre_soil_ros.bringup:main',
            'vehicle_host = tyre_soil_ros.vehicle_host:main',
            'vehicle_simulator = tyre_soil_ros.vehicle_host:vehicle_simulator',
            'vehicle_planner = tyre_soil_ros.vehicle_host:vehicle_planner',
            'tyre-soil = tyre_soil_ros.cli:main',
        ],
    },
)
