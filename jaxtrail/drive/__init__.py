"""Closed-loop trail following: courses, robots, scenery, the environment, episodes, policies.

* :mod:`jaxtrail.drive.courses`: the papers' three field courses as named, fixed centrelines
  (``straight100``, ``zigzag300``, ``zigzag500`` over two hills), random courses from a seed,
  and each course's own key (``course_key``).
* :mod:`jaxtrail.drive.robot`: unicycle kinematics, a decision's cycle (its latency under the
  previous command, then a metre under its own), the papers' reactive controller, and the
  aerial robot's station keeping.
* :mod:`jaxtrail.drive.scenery`: a course's forest and both cameras' views of a decision.
* :mod:`jaxtrail.drive.disturbances`: seeded events along a course that turn the ground robot
  into a limited-view pose, shared by every policy row of an episode.
* :mod:`jaxtrail.drive.env`: the course as an environment with gymnax's interface, its
  departure rule and the disturbances' recovery.
* :mod:`jaxtrail.drive.episodes`: episodes as loops over ``TrailEnv.step_env``, vmapped over
  episodes and policy rows, with interventions.
* :mod:`jaxtrail.drive.policies`: the papers' policies (ground, aerial, always fuse, gated)
  from a finished run's classifiers and heads.
* :mod:`jaxtrail.drive.metrics`: interventions per 100 m, recovery from disturbances and the
  other per-episode numbers.
* :mod:`jaxtrail.drive.rl` and :mod:`jaxtrail.drive.ppo` (imported on their own: they need the
  ``rl`` extra, gymnax): the course as a gymnax ``Environment``, and PPO to learn a policy on it.
"""

from jaxtrail.drive.courses import COURSES, Course, course, course_key, random_course
from jaxtrail.drive.disturbances import Disturbances
from jaxtrail.drive.env import EnvParams, EnvState, Observation, Rules, TrailEnv, View
from jaxtrail.drive.episodes import Decision, EpisodeResult, always, oracle, run_episode, run_episodes
from jaxtrail.drive.robot import (Controller, DroneState, RobotState, Station, advance, command, follow,
                                  relative_to_course, station_of)
from jaxtrail.drive.scenery import Scenery, course_scenery, render_views, sceneries

__all__ = [
    "COURSES", "Controller", "Course", "Decision", "Disturbances", "DroneState", "EnvParams", "EnvState",
    "EpisodeResult",
    "Observation", "RobotState", "Rules", "Scenery", "Station", "TrailEnv", "View", "advance", "always",
    "command", "course", "course_key", "course_scenery", "follow", "oracle", "random_course", "relative_to_course",
    "render_views", "run_episode", "run_episodes", "sceneries", "station_of",
]
