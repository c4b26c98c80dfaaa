"""soaring-autopilot: learned dynamic soaring, from the physics to a ROS 2 autopilot stack."""

from setuptools import find_packages, setup

PACKAGES = ["ds_sim", "ds_policy", "ds_mission", "ds_msgs_py"]

setup(
    name="soaring-autopilot",
    version="0.1.0",
    description="Learning step-level dynamic soaring in shear flow: simulator, RL, evaluation, ROS 2 stack",
    license="Apache-2.0",
    python_requires=">=3.10",
    packages=find_packages(include=[f"{p}*" for p in PACKAGES]),  # subpackages too (ds_mission.analysis...)
    package_data={"ds_policy": ["policies/*.pt", "policies/*.json", "policies/*.md", "policies/*_report/*"]},
    data_files=[
        *[("share/ament_index/resource_index/packages", [f"resource/{p}"]) for p in PACKAGES],
        ("share/soaring_autopilot", ["package.xml"]),
    ],
    install_requires=[
        "numpy>=1.26",
        "tqdm>=4.66",
        "scipy>=1.11",
        "matplotlib>=3.8",
        "gymnasium==1.4.0",
        "torch==2.13.0",
        "ros-rclpy==7.1.6",
        "ros-rmw-fastrtps-cpp==8.4.3",
        "ros-common-interfaces==5.3.6",
        "rosbags==0.11.9",
        "mcap==1.6.0",
        "casadi==3.8.2",
        "numba==0.68.1",
        "ray[default]==2.61.0",
        "tensorboard==2.22.0",
        "pyyaml>=6",
        "foxglove-sdk==0.30.3",
    ],
    extras_require={"test": ["pytest>=8", "pytest-xdist==3.8.0", "stable-baselines3==2.9.2", "moviepy==2.2.1", "websockets==17.4"]},
    entry_points={
        "console_scripts": [
            "ds-sim-node = ds_sim.sim_node:main",
            "ds-observation-node = ds_policy.observation_node:main",
            "ds-policy-node = ds_policy.policy_node:main",
            "ds-mission-node = ds_mission.mission_node:main",
            "ds-recorder = ds_mission.recorder:main",
            "ds-foxglove-live = ds_mission.foxglove_live:main",
        ],
    },
)
