"""ament_python / pip setup for gait_record."""

from setuptools import find_packages, setup

package_name = 'gait_record'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/gait_record']),
        ('share/gait_record', ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='gait-mpc team',
    maintainer_email='gait-mpc@example.org',
    description='MCAP rosbag2 recorder, metrics and figures.',
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'recorder = gait_record.ros_main:main',
    ]},
)
