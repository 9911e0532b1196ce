from setuptools import find_packages, setup

package_name = 'lambda_control_loop'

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
    description=('The in-process control loop node: robot driver, estimator and control law in '
                 'one real-time thread, ROS at the edges (like ros2_control).'),
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'control_loop = lambda_control_loop.entry:control_loop',
        ],
    },
)
