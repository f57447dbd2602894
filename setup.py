# SPDX-License-Identifier: Apache-2.0
"""ament_python packaging of ptstab_ros (Python packages ptstab_ros and plant_sim)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'ptstab_ros'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'bench', 'bench.*']),
    # The nodes' parameter schema, read through importlib.resources (ptstab_ros.param_schema)
    package_data={PACKAGE: ['parameters.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + PACKAGE + '/launch', sorted(glob('launch/*.py'))),
    ],
    install_requires=['setuptools'],
    # design(sys) with a python-control StateSpace (ptstab_ros.core.api); optional
    extras_require={'control': ['control>=0.10']},
    zip_safe=True,
    maintainer='ptstab maintainers',
    maintainer_email='ptstab@example.com',
    description='Bounded prescribed-time stabilization: controller, exact plant simulator, '
                'MCAP recorder as ROS 2 nodes',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'controller = ptstab_ros.controller_node:main',
            'plant = plant_sim.plant_node:main',
            'recorder = ptstab_ros.recorder:main',
            'ptstab = ptstab_ros.cli:main',
        ],
    },
)
