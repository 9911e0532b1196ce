from setuptools import find_packages, setup

package_name = 'lambda_common'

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
    description=('Run-time pieces every node shares: topic names and QoS, the node base class with '
                 'declared parameters, process options and main(), time stamps.'),
    license='Apache-2.0',
    tests_require=['pytest'],
)
