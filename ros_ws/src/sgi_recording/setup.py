from glob import glob

from setuptools import find_packages, setup

package_name = 'sgi_recording'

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
    maintainer='SGI lab',
    maintainer_email='sgi-lab@example.org',
    description='rosbag2-compatible MCAP recording: writer, recorder node, recovery and replay.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'recorder_node = sgi_recording.recorder_node:main',
            'bag_recover = sgi_recording.bag_recover:main',
            'bag_play = sgi_recording.replay_node:main',
        ],
    },
)
