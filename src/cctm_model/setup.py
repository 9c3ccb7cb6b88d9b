from setuptools import find_packages, setup

package_name = 'cctm_model'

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
    maintainer='cctm maintainers',
    maintainer_email='maintainers@users.noreply.github.com',
    description='Constant-curvature-and-torsion model of a pneumatic continuum manipulator.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'model_node = cctm_model.ros.model_node:main',
            'inverse_node = cctm_model.ros.inverse_node:main',
            'fit_node = cctm_model.ros.fit_node:main',
            'cctm-bag = cctm_model.ros.bag.cli:main',
            'cctm-eval = cctm_model.bag.evaluate:main',
            'cctm-calibrate = cctm_model.calibrate:main',
            'cctm-fit-muscle = cctm_model.fit_muscle:main',
            'cctm-sweep = cctm_model.sweep:main',
        ],
    },
)
