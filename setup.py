"""Maps the top-level folders under the one import root `camber` (see pyproject.toml)."""

from setuptools import find_packages, setup

ROOTS = {
    "camber.host": "host",
    "camber.slicer": "slicer",
    "camber.simulator": "simulator",
    "camber.firmware_profiles": "firmware_profiles",
}

packages = []
for name, folder in ROOTS.items():
    packages.append(name)
    packages += [f"{name}.{sub}" for sub in find_packages(folder)]

setup(package_dir=ROOTS, packages=packages)
