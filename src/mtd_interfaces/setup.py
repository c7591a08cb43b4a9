from setuptools import setup

package_name = 'mtd_interfaces'

setup(
    name=package_name,
    version='0.1.0',
    packages=['mtd_interfaces'],
    package_data={'mtd_interfaces': ['fastdds_lockstep.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='mtd maintainers',
    maintainer_email='maintainers@mtd-project.org',
    description='Topic names, QoS profiles and message conversions shared by the mtd nodes.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [],
    },
)
