"""Verify solutions against the mission's own geometry (not against the MIP)."""

from m3pdsl.verify.uav import bezier_points, verify_uav
from m3pdsl.verify.verdict import Check, Verdict

__all__ = ["Check", "Verdict", "bezier_points", "verify_uav"]
