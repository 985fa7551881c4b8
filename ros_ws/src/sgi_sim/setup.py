from glob import glob

from setuptools import find_packages, setup

package_name = 'sgi_sim'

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
    description=(
        'Quasi-2D DEM simulation of the SGI scene and '
        "the node that takes the real intruder's place."
    ),
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'sim_node = sgi_sim.sim_node:main',
            'sim_graph_trial = sgi_sim.graph_trial:main',
            'sim_campaign = sgi_sim.sim_campaign:main',
        ],
    },
)
