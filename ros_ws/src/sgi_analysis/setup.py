from setuptools import find_packages, setup

package_name = 'sgi_analysis'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='SGI lab',
    maintainer_email='sgi-lab@example.org',
    description='ROS-free analysis of recorded SGI trials: metrics, aggregates, figures, report.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'report = sgi_analysis.report:main',
            'whatif = sgi_analysis.whatif:main',
        ],
    },
)
