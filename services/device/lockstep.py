"""The simulated Falcon and the device mapping in one deterministic step, for lockstep studies.

A simulated operator calls ``step`` once per haptic tick with where its hand aims and the
repulsion the haptics core computed (robot frame, N); it gets the handle position, the velocity
command the device service would publish, and the force it rendered. Same order as the device
service's 1 kHz loop: read the handle, estimate its velocity, compute the device force
(centring spring-damper, z damping, repulsion, clamp), apply it over ``dt_s``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.device.falcon_sim import FalconParams, FalconSim, HandParams
from services.device.mapping import DeviceMapping, MappingParams, VelocityEstimator


@dataclass(frozen=True)
class DeviceTick:
    position: tuple  # handle after the step (m, device frame)
    linear_mps: float  # velocity command from that position
    angular_radps: float
    force: tuple  # device force applied during the step (N, after the clamp)


class SimulatedDevice:
    def __init__(
        self,
        mapping: MappingParams | None = None,
        falcon: FalconParams | None = None,
        hand: HandParams | None = None,
    ):
        self.mapping = DeviceMapping(mapping)
        m = self.mapping.p
        falcon = falcon or FalconParams(workspace_m=m.workspace_m, max_force_n=m.max_force_n)
        self.sim = FalconSim(falcon, hand)
        self.velocity = VelocityEstimator()

    def reset(self) -> None:
        self.sim.reset()
        self.velocity.reset()

    def step(self, dt_s: float, hand_target_xyz, repulsion_robot_xy=(0.0, 0.0)) -> DeviceTick:
        pos = self.sim.position
        force = self.mapping.device_force(pos, self.velocity.update(pos, dt_s), repulsion_robot_xy)
        new = self.sim.step(dt_s, hand_target_xyz, force)
        lin, ang = self.mapping.velocity_command(new)
        applied = self.sim.rendered_force
        return DeviceTick(
            position=tuple(float(v) for v in new),
            linear_mps=lin,
            angular_radps=ang,
            force=tuple(float(v) for v in np.asarray(applied)),
        )
