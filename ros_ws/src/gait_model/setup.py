"""ament_python / pip setup for gait_model."""

from setuptools import find_packages, setup

package_name = 'gait_model'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/gait_model']),
        ('share/gait_model', ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='gait-mpc team',
    maintainer_email='gait-mpc@example.org',
    description='Planar 5-link biped: anthropometry and symbolic Lagrangian dynamics (CasADi).',
    license='Apache-2.0',
)
