from setuptools import find_packages, setup

package_name = 'fayet_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml', 'README.md']),
        ('share/' + package_name + '/config', ['config/fayet_node.yaml']),
        ('share/' + package_name + '/launch', ['launch/fayet_node.launch.py']),
    ],
    # what fayet_identify and fayet_simulate need; the rest are extras, and a script that
    # needs one says which in one line (fayet_ros/console.py)
    install_requires=[
        'numpy>=1.26,<3',
        'scipy>=1.11,<2',
        'rosbags>=0.11,<0.12',
        'mcap>=1.2,<2',
        'apsw>=3.40',
        'urdf-parser-py>=0.0.4,<0.1',
        'pyyaml>=6,<7',
    ],
    extras_require={
        'plot': ['matplotlib>=3.8,<4'],
        'shapes': ['trimesh>=4.4,<6'],
        # ROS 2 Jazzy as wheels from the package index (the rmw wheel is needed by rclpy)
        'ros': [
            'ros-jazzy-rclpy==7.1.6',
            'ros-jazzy-common-interfaces==5.3.6',
            'ros-jazzy-rmw-fastrtps-cpp==8.4.3',
        ],
        # fayet_fleet: the distributed engine, Parquet tables, the progress bar
        'fleet': ['dask[distributed]>=2024.8,<2027', 'pyarrow>=15,<27', 'tqdm>=4.66,<5'],
    },
    zip_safe=True,
    maintainer='fayet_ros maintainers',
    maintainer_email='maintainers@fayet-ros.invalid',
    description='Online and offline identification of rigid-body inertia parameters '
                '(Fayet global inertia tensor, conjugate gradients).',
    license='Apache-2.0',
    python_requires='>=3.10',
    entry_points={
        'console_scripts': [
            'fayet_identify = fayet_ros.console:identify',
            'fayet_simulate = fayet_ros.console:simulate',
            'fayet_play = fayet_ros.console:play',
            'fayet_node = fayet_ros.console:node',
            'fayet_fleet = fayet_ros.console:fleet',
            'fayet_excite = fayet_ros.console:excite',
        ],
    },
)
