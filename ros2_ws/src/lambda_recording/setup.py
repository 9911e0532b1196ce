from setuptools import find_packages, setup

package_name = 'lambda_recording'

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
    maintainer='Lambda robot maintainers',
    maintainer_email='maintainers@lambda-robot.example.org',
    description=('Recorder and player of MCAP files in the rosbag2 layout, and the analysis of '
                 'recorded runs.'),
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'record = lambda_recording.entry:record',
            'play = lambda_recording.entry:play',
            'analyse = lambda_recording.entry:analyse',
        ],
    },
)
