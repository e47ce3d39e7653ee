from glob import glob

from setuptools import find_packages, setup

package_name = 'damper_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='damper_ros maintainers',
    maintainer_email='damper-ros@example.com',
    description='Sub-piston oil damper model (Watanabe & Yoshikawa 2024) as a ROS 2 force source.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'damper_node = damper_ros.node:main',
            'damper_rig = damper_ros.rig:main',
            'damper_demo = damper_ros.demo:main',
            'damper_sim = damper_ros.sim:main',
            'damper_bench = damper_ros.bench:main',
        ],
    },
)
