"""ament_python / pip setup for gait_contract."""

from setuptools import find_packages, setup

package_name = 'gait_contract'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/gait_contract']),
        ('share/gait_contract', ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='gait-mpc team',
    maintainer_email='gait-mpc@example.org',
    description='Shared contract: topic names, joint names, array layouts, records, errors, node API (pure Python).',
    license='Apache-2.0',
)
