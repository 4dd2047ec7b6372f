from glob import glob

from setuptools import setup

package_name = 'flexjoint_estimation'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name, package_name + '.arm', package_name + '.ee'],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml', 'LICENSE']),
        ('share/' + package_name + '/config', glob(package_name + '/config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},   # colcon test runs pytest only for packages that ask
    zip_safe=True,
    maintainer='flexjoint maintainers',
    maintainer_email='maintainers@flexjoint.invalid',
    description='Load-side state estimators (KKF/DKF) and estimator node (seed ch. 3-5).',
    license='Apache-2.0',
    entry_points={
        # flexjoint_estimation.cli: light parsers first, the heavy module after parsing (issue 19)
        'console_scripts': [
            'estimator_node = flexjoint_estimation.cli:estimator_node',
            'ee_estimator_node = flexjoint_estimation.cli:ee_estimator_node',
            'replay = flexjoint_estimation.cli:replay',
            'replay_ee = flexjoint_estimation.ee.replay:main',
        ],
    },
)
