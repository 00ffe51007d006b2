"""The paper's Python API (its appendix "LLM-Callable API"): 23 functions and `solve_problem`.

A program in the paper's format calls these names (and CVXPY) and runs unchanged; every call
goes to the primitives through one session (:mod:`m3pdsl.handbook.session`), which logs it.
:func:`call_log` returns the calls so far; :func:`m3pdsl.handbook.runner.run_program` runs a
program's text in a fresh session.
"""

from m3pdsl.handbook.functions import (
    add_base_target_constraints,
    add_collision_free_constraints,
    add_contact_selection_constraints,
    add_end_effector_constraints,
    add_kinematic_constraints,
    add_objective,
    add_reachability_constraints,
    add_region_membership_constraints,
    add_segment_assignment_constraints,
    add_spatial_relation_constraints,
    add_trajectory_continuity_constraints,
    add_trajectory_endpoint_constraints,
    add_wrench_constraints,
    augment_iris_regions,
    build_finger_select_object,
    build_grasp_object,
    generate_iris_regions,
    initialize_finger_selection_problem,
    initialize_footstep_problem,
    initialize_grasp_problem,
    initialize_kinematic_problem,
    initialize_trajectory_problem,
    sample_finger_contact_candidates,
)
from m3pdsl.handbook.session import current as _current
from m3pdsl.handbook.solve import solve_problem


def call_log() -> list[str]:
    """The running program's handbook calls, in order (its run log; not one of the 24 names)."""
    return list(_current().calls)


__all__ = [
    "add_base_target_constraints",
    "add_collision_free_constraints",
    "add_contact_selection_constraints",
    "add_end_effector_constraints",
    "add_kinematic_constraints",
    "add_objective",
    "add_reachability_constraints",
    "add_region_membership_constraints",
    "add_segment_assignment_constraints",
    "add_spatial_relation_constraints",
    "add_trajectory_continuity_constraints",
    "add_trajectory_endpoint_constraints",
    "add_wrench_constraints",
    "augment_iris_regions",
    "build_finger_select_object",
    "build_grasp_object",
    "generate_iris_regions",
    "initialize_finger_selection_problem",
    "initialize_footstep_problem",
    "initialize_grasp_problem",
    "initialize_kinematic_problem",
    "initialize_trajectory_problem",
    "sample_finger_contact_candidates",
    "solve_problem",
]
