"""ament_python package quad_sim: quadrotor plant, disturbances and debug nodes."""

import os

from setuptools import find_packages, setup

package_name = "quad_sim"
here = os.path.dirname(os.path.abspath(__file__))


def repo_config_files() -> list[tuple[str, list[str]]]:
    """data_files entries installing the repo-root ``config/`` tree into share/<pkg>/config.

    colcon requires data_files sources relative to this file; the repo keeps one ``config/``
    at its root, shared by both python packages (and mirrored in build/<pkg> by symlink-install,
    which sits at the same depth, so the relative path holds there too).
    """
    root = os.path.join(here, "..", "..", "config")
    entries = []
    for dirpath, _dirnames, filenames in sorted(os.walk(root)):
        files = sorted(
            os.path.relpath(os.path.join(dirpath, name), here)
            for name in filenames
            if name.endswith((".yaml", ".yml"))
        )
        if files:
            sub = os.path.relpath(dirpath, root)
            dest = os.path.normpath(os.path.join("share", package_name, "config", sub))
            entries.append((dest, files))
    return entries


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        *repo_config_files(),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Quad BSTC maintainers",
    maintainer_email="maintainers@quad-bstc.org",
    description="Quadrotor plant and disturbance nodes (ROS 2 Jazzy).",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "plant_node = quad_sim.nodes.plant_node:main",
            "disturbance_node = quad_sim.nodes.disturbance_node:main",
            "echo_state = quad_sim.nodes.echo_node:main",
            "standard_vehicle = quad_sim.examples.standard_vehicle:main",
        ],
    },
)
