"""Recordings for tests, examples and benchmarks, written with the real writers (rosbags, mcap,
pyarrow in LeRobot's layout), as ``numpy.testing`` is numpy's: importable by users writing
their own fixtures.

``recordings``: ROS 1/ROS 2 bags and Foxglove MCAP of a scripted arm. ``lerobot_datasets``:
LeRobot v2.1/v3.0 datasets. ``sim_sample``: the embedded pick-and-place sample.
"""
