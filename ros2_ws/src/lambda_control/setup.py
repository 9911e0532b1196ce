from glob import glob

from setuptools import find_packages, setup

package_name = 'lambda_control'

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
    maintainer='Lambda robot maintainers',
    maintainer_email='maintainers@lambda-robot.example.org',
    description=('ROS-free control: paths, feedforward by stable inversion, control laws, gain '
                 'design, reference buffer, metrics, offline closed loop.'),
    license='Apache-2.0',
    tests_require=['pytest'],
)
