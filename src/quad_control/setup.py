"""ament_python package quad_control: reference, controllers (the law registry), analysis."""

import ast
import os

from setuptools import find_packages, setup

package_name = "quad_control"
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


def law_executables() -> list[str]:
    """One ``<law>_node`` console script per law: each module of quad_control/core/controllers
    with a top-level ``LAW = ...`` (the registry's rule, read without importing the package)."""
    folder = os.path.join(here, package_name, "core", "controllers")
    names = []
    for fname in sorted(os.listdir(folder)):
        if not fname.endswith(".py") or fname.startswith("_"):
            continue
        with open(os.path.join(folder, fname), encoding="utf-8") as f:
            tree = ast.parse(f.read(), fname)
        targets = [t for n in tree.body if isinstance(n, ast.Assign) for t in n.targets]
        if any(getattr(t, "id", "") == "LAW" for t in targets):
            names.append(fname[:-3])
    return [f"{n}_node = quad_control.nodes.controller_node:main_{n}" for n in names]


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
    description="Reference, controller (one per registered law) and recorder nodes (ROS 2 Jazzy).",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "reference_node = quad_control.nodes.reference_node:main",
            *law_executables(),
            "controller_node = quad_control.nodes.controller_node:main",
            "recorder_node = quad_control.nodes.recorder_node:main",
            "composed_run = quad_control.composed:main",
            "quad-analyze = quad_control.analysis.cli:main",
            "quad-tune = quad_control.tuning.cli:main",
        ],
    },
)
