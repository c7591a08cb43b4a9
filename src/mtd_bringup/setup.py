from setuptools import setup

package_name = 'mtd_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=['mtd_bringup'],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', ['launch/mtd.launch.py']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='mtd maintainers',
    maintainer_email='maintainers@mtd-project.org',
    description='The mtd command line: sim, experiments, launch, replay, report, bandwidth.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': ['mtd = mtd_bringup.entry:main'],
    },
)
