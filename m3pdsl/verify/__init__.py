"""Verify solutions against the mission's own geometry (not against the MIP)."""

from m3pdsl.verify.arm import verify_chain
from m3pdsl.verify.biped import verify_footsteps
from m3pdsl.verify.grasp import verify_contacts
from m3pdsl.verify.mission import Plan, verify_mission
from m3pdsl.verify.uav import bezier_points, verify_uav
from m3pdsl.verify.verdict import Check, Verdict

__all__ = [
    "Check",
    "Plan",
    "Verdict",
    "bezier_points",
    "verify_chain",
    "verify_contacts",
    "verify_footsteps",
    "verify_mission",
    "verify_uav",
]
