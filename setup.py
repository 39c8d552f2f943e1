"""ament_python build of orientation_planner (colcon and pip both use it)."""

from glob import glob

from setuptools import Extension, find_packages, setup

package_name = 'orientation_planner'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*_launch.py')),
    ],
    # The planning core's compiled loops (core/kernels.py): optional, the numpy twins run where
    # no C compiler is. No fused multiply-adds and no -ffast-math (-O3 keeps IEEE order): the
    # numbers are those of the numpy twins.
    ext_modules=[Extension('orientation_planner.core._kernels',
                           ['orientation_planner/core/_kernels.c'],
                           extra_compile_args=['-O3', '-ffp-contract=off'], optional=True)],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='orientation_planner developers',
    maintainer_email='dev@orientation-planner.invalid',
    description='Smooth orientation planning with Euler-parameter cubic splines.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'orientation-planner = orientation_planner.cli:main',
            'planner_node = orientation_planner.ros.node:main',
        ],
    },
)
