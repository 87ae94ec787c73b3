"""Export: MoveBench demonstrations as datasets of other tools.

``lerobot_v3``: one LeRobot v3.0 dataset (parquet) from ``movebench demos`` files
(docs/lerobot.md).
"""
