from setuptools import find_packages, setup

package_name = 'lambda_hardware'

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
    description=('ROS-free hardware side: the RobotDriver interface, the simulated robot behind '
                 'it, command supervision (hold, saturation, watchdog) and loop monitoring.'),
    license='Apache-2.0',
    tests_require=['pytest'],
)
