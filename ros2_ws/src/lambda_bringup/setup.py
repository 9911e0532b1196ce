from glob import glob

from setuptools import find_packages, setup

package_name = 'lambda_bringup'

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
    description='Parameter files, experiment runner, composed deployment and the offline studies.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'model_report = lambda_bringup.studies.model_report:main',
            'identify_friction = lambda_bringup.identify_friction:main',
            'compare = lambda_bringup.studies.compare:main',
            'robustness = lambda_bringup.studies.robustness:main',
            'experiment = lambda_bringup.entry:experiment',
            'composed = lambda_bringup.entry:composed',
            'live_view = lambda_bringup.entry:live_view',
        ],
    },
)
