from glob import glob

from setuptools import setup

package_name = 'flexjoint_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name, package_name + '.fanuc', package_name + '.ident', package_name + '.model'],
    package_data={'flexjoint_sim': ['config/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml', 'LICENSE']),
        ('share/' + package_name + '/config', glob(package_name + '/config/*.yaml')),
        # generated from config/*.yaml by `generate_urdf`; test/fanuc/test_urdf.py holds them equal
        ('share/' + package_name + '/urdf', glob('urdf/*.urdf')),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},   # colcon test runs pytest only for packages that ask
    zip_safe=True,
    maintainer='flexjoint maintainers',
    maintainer_email='maintainers@flexjoint.invalid',
    description='Flexible-joint robot plant simulator: models, sensors, trajectories, plant node '
                '(seed ch. 2, App. A/B).',
    license='Apache-2.0',
    entry_points={
        # flexjoint_sim.cli: a node's --help without importing the node (issue 19)
        'console_scripts': [
            'plant_node = flexjoint_sim.cli:plant_node',
            'arm_trajectory = flexjoint_sim.cli:arm_trajectory',
            'generate_urdf = flexjoint_sim.urdf:main',
        ],
    },
)
