"""Closed-loop trail following, the first part: courses, the robot, the controller, episodes.

* :mod:`jaxtrail.drive.courses`: the papers' three field courses as named, fixed centrelines
  (``straight100``, ``zigzag300``, ``zigzag500``) and random courses from a seed.
* :mod:`jaxtrail.drive.robot`: unicycle kinematics, one decision per metre, a command that
  takes effect after its latency, and the papers' reactive controller.
* :mod:`jaxtrail.drive.episodes`: an episode as one ``lax.scan`` over decisions, vmappable
  over episodes, with interventions (a departure puts the robot back on the centreline).

The policies here steer from the robot's pose (the oracle that follows the true trail
direction, and constant test policies); policies that look at rendered camera images come
with the environment (docs/METHOD.md, control and platform).
"""

from jaxtrail.drive.courses import COURSES, Course, course, random_course
from jaxtrail.drive.episodes import EpisodeConfig, EpisodeResult, always, oracle, run_episode, run_episodes
from jaxtrail.drive.robot import Controller, RobotState, advance, command, relative_to_course

__all__ = [
    "COURSES", "Controller", "Course", "EpisodeConfig", "EpisodeResult", "RobotState", "advance", "always",
    "command", "course", "oracle", "random_course", "relative_to_course", "run_episode", "run_episodes",
]
