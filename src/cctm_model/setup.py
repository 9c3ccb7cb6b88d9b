import os
from glob import glob

from setuptools import find_packages, setup

package_name = "cctm_model"


def config_files():
    """The repository's config/ (one level above src/, outside this package's folder) ->
    share/cctm_model/config/..., keeping its layout, so that an arm's relative muscle path
    (../muscle.yaml) holds in the installed copy too and package://cctm_model/config/... and
    bare arm names find them."""
    here = os.path.dirname(os.path.abspath(__file__))
    top = os.path.join(here, "..", "..", "config")
    groups = {}
    for path in sorted(glob(os.path.join(top, "**", "*"), recursive=True)):
        if os.path.isfile(path):
            folder = os.path.relpath(os.path.dirname(path), top)
            target = os.path.normpath(os.path.join("share", package_name, "config", folder))
            groups.setdefault(target, []).append(os.path.relpath(path, here))
    if not groups:
        raise RuntimeError(f"no config files found under {top}")
    return sorted(groups.items())


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        *config_files(),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="cctm maintainers",
    maintainer_email="maintainers@users.noreply.github.com",
    description="Constant-curvature-and-torsion model of a pneumatic continuum manipulator.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "model_node = cctm_model.ros.model_node:main",
            "inverse_node = cctm_model.ros.inverse_node:main",
            "fit_node = cctm_model.ros.fit_node:main",
            "cctm-bag = cctm_model.ros.bag.cli:main",
            "cctm-eval = cctm_model.cli.evaluate:main",
            "cctm-calibrate = cctm_model.cli.calibrate:main",
            "cctm-fit-muscle = cctm_model.cli.fit_muscle:main",
            "cctm-sweep = cctm_model.cli.sweep:main",
        ],
    },
)
