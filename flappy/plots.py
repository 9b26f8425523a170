"""The notebooks' figures under one name (``from flappy import plots``), each drawn in its problem's module.

Shared by the three notebooks: :mod:`flappy.figures` (courses, losses, the double pipe,
crash causes). Problem 1: :mod:`flappy.figures_bc`; Problem 2: :mod:`flappy.figures_flow`
(its 2-D warm-up: :mod:`flappy.warmup`); Problem 3: :mod:`flappy.figures_dagger`.
"""

from flappy.figures import (BC_COLOUR, CRASH_CAUSES, EXPERT_COLOUR, FLOW_COLOUR, approaching_double_pipe,
                            crash_counts_by_pipe, plot_crash_causes, plot_crash_causes_by_pipe, plot_losses,
                            show_courses)
from flappy.figures_bc import plot_bc_data_study, plot_chunks_at_double_pipe
from flappy.figures_dagger import (height_off_the_expert, plot_dagger_progress, plot_label_budget, plot_state_drift,
                                   plot_tilt_drift, plot_tilt_states)
from flappy.figures_flow import flow_trajectories, plot_flow_trajectories, plot_num_steps, plot_samples_at_state

__all__ = [
    "BC_COLOUR", "CRASH_CAUSES", "EXPERT_COLOUR", "FLOW_COLOUR", "approaching_double_pipe", "crash_counts_by_pipe",
    "flow_trajectories", "height_off_the_expert", "plot_bc_data_study", "plot_chunks_at_double_pipe",
    "plot_crash_causes", "plot_crash_causes_by_pipe", "plot_dagger_progress", "plot_flow_trajectories", "plot_label_budget",
    "plot_losses", "plot_num_steps", "plot_samples_at_state", "plot_state_drift", "plot_tilt_drift",
    "plot_tilt_states", "show_courses",
]
