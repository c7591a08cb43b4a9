from setuptools import setup

package_name = 'mtd_core'

setup(
    name=package_name,
    version='0.1.0',
    packages=['mtd_core', 'mtd_core.algorithms'],
    package_data={'mtd_core': ['scenarios/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='mtd maintainers',
    maintainer_email='maintainers@mtd-project.org',
    description='The ROS-free science of mtd: geometry, world stepping, algorithms, metrics.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [],
    },
)
