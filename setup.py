"""ament_python build of delay_rl_ros: executables land in lib/delay_rl_ros (for `ros2 run`)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "delay_rl_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/urdf", glob("urdf/*.urdf")),
        (f"share/{PACKAGE}/models", glob("models/*.xml")),
        # colcon puts <prefix>/bin on PATH: `delay-rl` works after `source install/setup.bash`
        ("bin", ["scripts/delay-rl"]),
        (f"share/{PACKAGE}/layouts", glob("layouts/*.json") + glob("layouts/*.xml")),
    ],
    # What the package's modules import at import time (test/test_dependencies.py checks it);
    # the ROS packages come from ROS, the pinned versions from requirements.txt.
    install_requires=["setuptools", "numpy", "numba", "gymnasium", "mcap", "PyYAML", "psutil",
                      "scipy", "zstandard", "foxglove-sdk", "websockets"],
    zip_safe=False,
    maintainer="delay_rl_ros maintainers",
    maintainer_email="maintainers@delay-rl-ros.org",
    description="Memoryless TD learning under control delay (dSARSA/dQ) as a ROS 2 control stack.",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "delay-rl = delay_rl_ros.cli.main:main",
            "sim_node = delay_rl_ros.nodes.sim_node:main",
            "delay_node = delay_rl_ros.nodes.delay_node:main",
            "learner_node = delay_rl_ros.nodes.learner_node:main",
            "recorder_node = delay_rl_ros.nodes.recorder_node:main",
            "replay_node = delay_rl_ros.nodes.replay_node:main",
            "foxglove_node = delay_rl_ros.nodes.foxglove_node:main",
        ],
    },
)
