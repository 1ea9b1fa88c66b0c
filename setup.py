"""ament_python package: flex_instrument_sim."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "flex_instrument_sim"
#: ROS 2 Jazzy from PyPI: always the ros-jazzy-* names (the unpinned ros-* are a newer distribution).
ROS = ["ros-jazzy-rclpy[fastrtps]>=7.1,<8", "ros-jazzy-common-interfaces>=5.3,<6"]
#: `view` (ROS to the Foxglove app): the Foxglove WebSocket protocol served by Foxglove's own
#: maintained server (advertisements, subscriptions, per-client queues) instead of one written here;
#: websockets: the client that `bench --ros`'s view part and the tests connect with, written from
#: the protocol's specification on a plain WebSocket library (not with the SDK the server uses).
VIEW = ["foxglove-sdk>=0.30,<0.31", "websockets>=17,<18"]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/config/sweeps", glob("config/sweeps/*.yaml")),
        (f"share/{PACKAGE}/config/foxglove", glob("config/foxglove/*.json")),
    ],
    python_requires=">=3.10",
    install_requires=[
        "numpy>=1.26,<3",
        "scipy>=1.15,<2",  # differential_evolution(rng=...)
        "numba>=0.59,<1",
        "pyyaml>=6,<7",
        "matplotlib>=3.8,<4",
        "tqdm>=4.66,<5",
        "mcap>=1.1,<2",
        "zstandard>=0.22,<1",  # mcap's zstd chunk compression
        # message definitions, type hashes and CDR decoding of any recorded type without ROS
        "rosbags>=0.10,<1",
        # the drive's jerk-limited moves (core/plant.py): a well-kept online trajectory generator
        # instead of a hand-written jerk-limited planner
        "ruckig>=0.12,<1",
        # sweeps and the paper study run their cases as tasks on a Dask cluster (an embedded
        # LocalCluster by default, or a scheduler's address); calendar versions, tested on 2026.11
        "dask[distributed]>=2024.1,<2027",
        # insertion.gif: matplotlib's animation writes GIFs with Pillow (matplotlib needs it too)
        "pillow>=10",
        # the learning environments (flex_instrument_sim/gym): the interface learning libraries
        # (Stable-Baselines3, CleanRL, TorchRL, RLlib) take, with its env checker and vector API;
        # writing a look-alike here would fit none of them
        "gymnasium>=1.0,<2",
        # numba's threading layer for the batched environment's prange (numba takes TBB first when it
        # is installed): TBB's work stealing lets the calling thread take over the work of a thread
        # that another process holds off its core, where numba's OpenMP and workqueue layers split
        # the instruments in fixed halves and wait for both (several times slower than one thread
        # on a loaded machine)
        "tbb>=2021.6,<2024",
    ],
    extras_require={
        "ros": [*ROS, *VIEW],
        # the tests start the node, prove the colcon build, check the layers and lint
        "test": [*ROS, *VIEW, "pytest>=8,<10", "pytest-xdist>=3.5,<4", "colcon-common-extensions>=0.3,<1", "import-linter>=2,<3",
                 "ruff>=0.6,<1"],
    },
    zip_safe=False,
    maintainer="flex_instrument_sim maintainers",
    maintainer_email="maintainers@users.noreply.flexinstrumentsim.example",
    description="Virtual plant of a flexible endoscopic instrument in an access channel (ROS 2).",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            f"flex-instrument-sim = {PACKAGE}.apps.cli:main",
            # the executables `ros2 run flex_instrument_sim <name>` finds (setup.cfg puts them in lib/<package>)
            f"plant = {PACKAGE}.ros.plant_node:main",
            f"drive = {PACKAGE}.ros.driver_node:main",
        ],
        "pytest11": [f"{PACKAGE} = {PACKAGE}.pytest_plugin"],
    },
)
