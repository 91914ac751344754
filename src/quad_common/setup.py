"""ament_python package quad_common: what quad_sim and quad_control both use."""

from setuptools import find_packages, setup

package_name = "quad_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Quad BSTC maintainers",
    maintainer_email="maintainers@quad-bstc.org",
    description="Shared schema, state layout, vehicle/actuator model, codec and node glue.",
    license="Apache-2.0",
)
