"""ament_python / pip setup for gait_plant."""

from setuptools import find_packages, setup

package_name = 'gait_plant'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/gait_plant']),
        ('share/gait_plant', ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='gait-mpc team',
    maintainer_email='gait-mpc@example.org',
    description='Multibody plant: integrates the 5-link model under MPC torques, and its node.',
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'plant = gait_plant.ros_main:main',
    ]},
)
