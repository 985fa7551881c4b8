from glob import glob

from setuptools import find_packages, setup

package_name = 'sgi_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # ros2 launch sgi_bringup <file> looks here.
        ('share/' + package_name + '/launch', glob('launch/*.launch.xml')),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='SGI lab',
    maintainer_email='sgi-lab@example.org',
    description=(
        'Bring-up of the SGI lab and sim graphs: launch files, the sgi_lab supervisor, '
        'the optional Foxglove live view.'
    ),
    license='Apache-2.0',
    extras_require={'test': ['pytest'], 'live': ['foxglove-sdk']},
    entry_points={
        'console_scripts': [
            'sgi_lab = sgi_bringup.lab_cli:main',
            'live_view_node = sgi_bringup.live_view_node:main',
        ],
    },
)
