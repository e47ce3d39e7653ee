# Copyright 2026 damper_ros maintainers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.


from glob import glob

from setuptools import Extension, find_packages, setup
from setuptools.command.build_ext import build_ext

package_name = 'damper_ros'


class OptionalBuildExt(build_ext):
    """
    The C kernel is a speed-up only: without a compiler the package installs and runs in Python.

    A build failure, in setting up the compiler (``run``) or in compiling (``build_extension``),
    is reported and skipped.
    """

    def run(self):
        self._optional(super().run)

    def build_extension(self, ext):
        self._optional(super().build_extension, ext)

    @staticmethod
    def _optional(step, *args):
        try:
            step(*args)
        except Exception as exc:  # noqa: BLE001 - any build failure: fall back to the Python loops
            print(f'damper_ros: C kernel not built ({exc}); the model runs its Python loops')


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'benchmarks', 'benchmarks.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xml')),
    ],
    # the model's hot loops, compiled; same numbers as the Python (damper_ros/core/_kernel.c)
    ext_modules=[
        Extension(
            f'{package_name}.core._kernel',
            [f'{package_name}/core/_kernel.c'],
            depends=[f'{package_name}/core/_formulas.h'],
            extra_compile_args=['-O2', '-ffp-contract=off'],
        ),
        # the batch stepper's loop over arrays, vectorised (damper_ros/core/_batch.c)
        Extension(
            f'{package_name}.core._batch',
            [f'{package_name}/core/_batch.c'],
            depends=[f'{package_name}/core/_formulas.h'],
            extra_compile_args=[
                '-O3', '-fno-math-errno', '-fno-trapping-math', '-ffp-contract=off'
            ],
        ),
        # the sample clock's lower hull, same integers as stamps.PythonHull (core/_hull.c)
        Extension(
            f'{package_name}.core._hull',
            [f'{package_name}/core/_hull.c'],
            extra_compile_args=['-O2'],
        ),
    ],
    cmdclass={'build_ext': OptionalBuildExt},
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='damper_ros maintainers',
    maintainer_email='damper-ros@example.com',
    description='Sub-piston oil damper model (Watanabe & Yoshikawa 2024) as a ROS 2 force source.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'damper_node = damper_ros.ros.entry:node_main',
            'damper_managed_node = damper_ros.ros.entry:managed_main',
            'damper_rig = damper_ros.ros.rig:main',
            'damper_demo = damper_ros.tools.demo:main',
            'damper_sim = damper_ros.tools.sim:main',
            'damper_dyno = damper_ros.tools.dyno:main',
            'damper_fit = damper_ros.tools.fit:main',
            'damper_sweep = damper_ros.tools.sweep:main',
            'damper_watch = damper_ros.ros.watch:main',
        ],
    },
)
