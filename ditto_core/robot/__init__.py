"""The robot: the Panda model (one URDF for Pinocchio and MuJoCo), IK, grasps and motion plans."""

from ditto_core.robot.grasp import ContactGraspNet, Grasp, GraspConfig, rank_grasps, sample_antipodal_grasps
from ditto_core.robot.ik import IKConfig, IKResult, solve_ik, solve_path
from ditto_core.robot.panda import ARM_JOINTS, Q_HOME, TCP_FRAME, PandaKinematics, panda_mjcf, panda_urdf_path
from ditto_core.robot.plan import MotionPlan, PlanConfig, plan_motion
from ditto_core.robot.timing import TimedPath, time_parameterize

__all__ = [
    "ARM_JOINTS",
    "Q_HOME",
    "TCP_FRAME",
    "ContactGraspNet",
    "Grasp",
    "GraspConfig",
    "IKConfig",
    "IKResult",
    "MotionPlan",
    "PandaKinematics",
    "PlanConfig",
    "TimedPath",
    "panda_mjcf",
    "panda_urdf_path",
    "plan_motion",
    "rank_grasps",
    "sample_antipodal_grasps",
    "solve_ik",
    "solve_path",
    "time_parameterize",
]
