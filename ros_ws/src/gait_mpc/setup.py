"""ament_python / pip setup for gait_mpc."""

from setuptools import find_packages, setup

package_name = 'gait_mpc'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/gait_mpc']),
        ('share/gait_mpc', ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='gait-mpc team',
    maintainer_email='gait-mpc@example.org',
    description='End-point nonlinear MPC (CasADi) standing in for the central nervous system, and its node.',
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'mpc = gait_mpc.ros_main:main',
    ]},
)
