"""ament_python / pip setup for gait_bringup."""

from glob import glob

from setuptools import setup

package_name = 'gait_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=[],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/gait_bringup']),
        ('share/gait_bringup', ['package.xml']),
        (f'share/{package_name}/launch', glob('launch/*.launch.py')),
        (f'share/{package_name}/config', glob('config/*.yaml') + glob('config/*.json')),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='gait-mpc team',
    maintainer_email='gait-mpc@example.org',
    description='Launch file and YAML parameters for the gait node graph.',
    license='Apache-2.0',
)
