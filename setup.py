"""The ROS side of the install: data files that make a prefix an ament/colcon prefix.

The project's metadata, dependencies and console scripts are in pyproject.toml; this
file only adds what pyproject.toml cannot say without a deprecated table, and it is the
file colcon's ament_python build runs. Paths are relative to the install prefix (a
venv, ``pip install --prefix P``, or colcon's ``install/esail_ros``):

- ``share/ament_index/resource_index/packages/esail_ros``: the ament index marker, by
  which ``ament_index_python.get_package_prefix('esail_ros')`` finds the prefix;
- ``share/esail_ros/package.xml``, the launch file and the case parameter files;
- ``lib/esail_ros/<executable>``: where ``ros2 run`` and launch_ros look for the
  executables (small launchers that hand over to the console scripts in ``bin/``).
"""

from glob import glob

from setuptools import setup
from setuptools.dist import Distribution

PACKAGE = "esail_ros"
EXECUTABLES = ("esail", "esail-simulator", "esail-controller", "esail-recorder",
               "esail-foxglove")



class _Distribution(Distribution):
    """colcon reads the configured distribution back with ``ast.literal_eval`` of its
    repr; setuptools keeps pyproject's ``requires-python`` as a ``SpecifierSet``, which
    does not read back. It becomes the string a ``python_requires=`` argument would be."""

    def parse_config_files(self, *args, **kwargs):
        super().parse_config_files(*args, **kwargs)
        for obj in (self, self.metadata):
            value = getattr(obj, "python_requires", None)
            if value is not None and not isinstance(value, str):
                obj.python_requires = str(value)


setup(
    distclass=_Distribution,
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", ["launch/esail.launch.py"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/case_*.yaml"))),
        (f"lib/{PACKAGE}", [f"resource/lib/{name}" for name in EXECUTABLES]),
    ],
)
