"""The uvs_gym environments: one small module per task on the shared servoing base."""

from uvs_gym.envs.base import ServoEnv
from uvs_gym.envs.micro_position import MicroPositionEnv
from uvs_gym.envs.micro_trajectory import MicroTrajectoryEnv
from uvs_gym.envs.pa10_trajectory import PA10TrajectoryEnv
from uvs_gym.envs.shape_align import PA10ShapeAlignEnv
from uvs_gym.envs.task import Task, TaskContext

__all__ = [
    "MicroPositionEnv",
    "MicroTrajectoryEnv",
    "PA10ShapeAlignEnv",
    "PA10TrajectoryEnv",
    "ServoEnv",
    "Task",
    "TaskContext",
]
