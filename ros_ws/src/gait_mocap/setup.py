"""ament_python / pip setup for gait_mocap."""

from setuptools import find_packages, setup

package_name = 'gait_mocap'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/gait_mocap']),
        ('share/gait_mocap', ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='gait-mpc team',
    maintainer_email='gait-mpc@example.org',
    description='Motion capture: BVH/C3D readers, sagittal angles, gait events, step plans, playback node.',
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'playback = gait_mocap.ros_main:main',
    ]},
)
