"""Location of the packaged xArm6 URDF (shared by SAPIEN, ManiSkill's IK and Pinocchio)."""

from pathlib import Path

URDF_PATH = Path(__file__).resolve().parent / "assets" / "xarm6.urdf"
"""The one URDF every consumer loads (SPEC §6: all three must agree)."""
