from setuptools import find_packages, setup

package_name = "cctm_sim_driver"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="cctm maintainers",
    maintainer_email="maintainers@users.noreply.github.com",
    description="Simulated pressure regulator and fiducial camera for the cctm continuum arm.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "regulator_sim = cctm_sim_driver.regulator_sim:main",
            "camera_sim = cctm_sim_driver.camera_sim:main",
            "bringup = cctm_sim_driver.bringup:main",
        ],
    },
)
