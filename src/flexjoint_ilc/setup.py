from glob import glob

from setuptools import setup

package_name = 'flexjoint_ilc'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name, package_name + '.arm'],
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
    description='Iterative learning control: laws, bag recorder, trainer, learning campaigns (seed ch. 8-10).',
    license='Apache-2.0',
    entry_points={
        # flexjoint_ilc.cli: light parsers first, the heavy module after parsing (issue 19)
        'console_scripts': [
            'recorder_node = flexjoint_ilc.cli:recorder_node',
            'trainer = flexjoint_ilc.cli:trainer',
            'recover = flexjoint_ilc.recover:main',
            'campaign = flexjoint_ilc.cli:campaign',
            'beta = flexjoint_ilc.convergence:main',
            'experiments = flexjoint_ilc.experiments:main',
            'reproduce_ch8 = flexjoint_ilc.reproduce:main',
            'sweep = flexjoint_ilc.sweep:main',
            'reproduce_ident = flexjoint_ilc.reproduce_ident:main',
            'excite = flexjoint_ilc.cli:excite',
            'identify = flexjoint_ilc.cli:identify',
            'reproduce_ch9 = flexjoint_ilc.cli:reproduce_ch9',
        ],
    },
)
