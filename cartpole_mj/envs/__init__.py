"""dm_control / dm_env integration.

* :mod:`.environment`: the project's MuJoCo plant as a ``dm_env`` environment (:func:`make_env`).
* :mod:`.suite_plant`: dm_control's own ``cartpole`` (swingup / balance) behind the plant port, with a
  feedback-linearising force adapter (:class:`SuitePlant`).
* :mod:`.suite_design`: gains, Ebar* and gates for the suite pole from the project's design code.
* :mod:`.score`: suite returns of every scheme/stabiliser over seeded episodes.
* :mod:`.suite_reward`: the suite's reward formulas as functions of the explicit state.
* :func:`cartpole_mj.core.headless.choose_headless_gl` (called here, before dm_control and mujoco are
  imported): ``MUJOCO_GL`` chosen (EGL, else OSMesa) when there is no display.
* :mod:`.policy`: any scheme of the package as a Gymnasium or dm_env policy.
"""

import warnings

from cartpole_mj.core.headless import choose_headless_gl

choose_headless_gl()  # before anything below imports mujoco / dm_control (they read MUJOCO_GL once)

# dm_control probes GLFW at import; on a headless machine that only warns (nothing here renders)
warnings.filterwarnings("ignore", message=".*The DISPLAY environment variable is missing")

from cartpole_mj.envs.environment import CartPoleTask, make_env  # noqa: E402
from cartpole_mj.envs.score import EpisodeResult, run_episode, scheme_combinations, score  # noqa: E402
from cartpole_mj.envs.suite_design import SuiteDesign, acceleration_budget, design_for_suite  # noqa: E402
from cartpole_mj.plant.suite_plant import SuitePendulum, SuitePlant, load_suite, suite_pendulum  # noqa: E402

__all__ = [
           "CartPoleTask",
           "EpisodeResult",
           "SuiteDesign",
           "SuitePendulum",
           "SuitePlant",
           "acceleration_budget",
           "design_for_suite",
           "load_suite",
           "make_env",
           "run_episode",
           "scheme_combinations",
           "score",
           "suite_pendulum",
]
