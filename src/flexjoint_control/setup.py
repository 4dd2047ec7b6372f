from glob import glob

from setuptools import setup

package_name = 'flexjoint_control'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml', 'LICENSE']),
        ('share/' + package_name + '/config', glob(package_name + '/config/*.yaml')),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},   # colcon test runs pytest only for packages that ask
    zip_safe=True,
    maintainer='flexjoint maintainers',
    maintainer_email='maintainers@flexjoint.invalid',
    description='Real-time controllers (feedforward + PID, friction compensation, DOB, ARC) '
                'and controller node (seed ch. 6-7).',
    license='Apache-2.0',
    entry_points={
        # flexjoint_control.cli: light parsers first, the heavy module after parsing (issue 19)
        'console_scripts': [
            'controller_node = flexjoint_control.cli:controller_node',
            'repro_ch6 = flexjoint_control.cli:repro_ch6',
            # the estimation studies of ch. 3-5 close the loop with the baseline controller: they live here
            'reproduce = flexjoint_control.cli:reproduce',
            'reproduce_ee = flexjoint_control.cli:reproduce_ee',
            'reproduce_arm = flexjoint_control.cli:reproduce_arm',
            'repro_ch7 = flexjoint_control.cli:repro_ch7',
        ],
    },
)
