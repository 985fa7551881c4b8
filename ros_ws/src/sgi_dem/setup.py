from glob import glob

from setuptools import find_packages, setup

package_name = 'sgi_dem'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    # the ROM coefficients (python -m sgi_dem.rom fit) and the ladder error table
    # (bench/bench_ladder.py), read by the ROM plant and plant auto
    package_data={package_name: ['rom/*.json', 'ladder_errors.json']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='SGI lab',
    maintainer_email='sgi-lab@example.org',
    description='Quasi-2D DEM of the SGI scene (imports nothing of the workspace but sgi_common).',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'prepare_bed = sgi_dem.cli:prepare_bed_main',
        ],
    },
)
