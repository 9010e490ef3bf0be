"""One real robot's walling controller: its own readings in, (mode, heading, speed) out.

Needs NumPy only (plus onnxruntime for the RL policy): no numba, no torch, no pydantic, so it runs
on a small robot computer. The decisions equal the batched simulator's, decision for decision
(tests/test_robot.py replays simulator trajectories robot by robot). docs/deploy.md says how to
run it at 10 Hz and what a ROS 2 node would wrap.

    from swarmwall.robot import RobotParams, SMController

    params = RobotParams.load("robot_params.json")      # written by RobotParams.from_config(cfg).save(...)
    ctrl = SMController(params, robot=7)
    d = ctrl.step([(0.8, 0.3, 0, 1), (1.9, -2.0, 1, 1)], heading=odometry_yaw)
    drive(d.heading, d.speed); broadcast_moving_bit(d.moving)
"""

from swarmwall.robot.behaviours import Reading
from swarmwall.robot.controllers import RL_MODES, RL_SEEK_MODES, SM_STATES, Decision, RLController, SMController
from swarmwall.robot.onnx_policy import OnnxPolicy
from swarmwall.robot.params import RobotParams

__all__ = ["Decision", "OnnxPolicy", "RL_MODES", "RL_SEEK_MODES", "RLController", "Reading", "RobotParams",
           "SMController", "SM_STATES"]
