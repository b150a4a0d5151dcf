"""ament_python / pip setup for gait_reference."""

from setuptools import find_packages, setup

package_name = 'gait_reference'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/gait_reference']),
        ('share/gait_reference', ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='gait-mpc team',
    maintainer_email='gait-mpc@example.org',
    description='Analytic ballistic step reference (linearised BVP in normal coordinates) and its node.',
    license='Apache-2.0',
    entry_points={'console_scripts': [
        'reference = gait_reference.ros_main:main',
    ]},
)
