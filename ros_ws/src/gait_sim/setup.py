"""ament_python / pip setup for gait_sim."""

from setuptools import find_packages, setup

package_name = 'gait_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/gait_sim']),
        ('share/gait_sim', ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='gait-mpc team',
    maintainer_email='gait-mpc@example.org',
    description='Offline engine: in-process runtime and the gait-sim / gait-mocap command line.',
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'gait-sim = gait_sim.cli.main:main',
        'gait-mocap = gait_mocap.cli:main',
        'gait-ros-check = gait_sim.ros_check:main',
    ]},
)
