"""ament_python / pip setup for gait_ros."""

from setuptools import find_packages, setup

package_name = 'gait_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/gait_ros']),
        ('share/gait_ros', ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='gait-mpc team',
    maintainer_email='gait-mpc@example.org',
    description='The thin rclpy adapter: runs any ROS-free gait node as an rclpy node.',
    license='Apache-2.0',
)
