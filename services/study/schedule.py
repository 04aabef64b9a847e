"""When each part of the lockstep loop runs: whole numbers of the tick below it.

    physics step (sim timestep_s, 2.5 ms)
      x physics_per_tick   -> a device tick (haptics, device I/O, operator, command)
      x ticks_per_frame    -> a camera frame (saliency, mapper, memory)
      x frames_per_occupancy      -> the mapper's occupancy window reaches haptics
      x frames_per_attentiveness  -> the memory's attentiveness window reaches haptics

The rates come from the fields the services and the study already have: the device
and camera rates of ``LockstepParams``, the mapper's ``occupancy_period_s`` and the
memory's ``publish_period_s`` (the periods their nodes publish on). A rate that is not
a whole number of the tick below it is refused (``ValueError`` naming both fields):
the loop can only run it at a neighbouring whole number, which is another rate than
the one the configuration says.
"""

from __future__ import annotations

from dataclasses import dataclass

_TOLERANCE = 1e-6


def whole(period_s: float, period_name: str, tick_s: float, tick_name: str) -> int:
    """``period_s / tick_s`` as a whole number (at least 1), else ValueError naming both."""
    ratio = period_s / tick_s
    n = round(ratio)
    if n < 1 or abs(n - ratio) > _TOLERANCE * max(1.0, ratio):
        raise ValueError(
            f"{period_name}: {period_s:g} s is not a whole number of {tick_name} "
            f"({tick_s:g} s; ratio {ratio:.6g}); the lockstep study runs every part on whole "
            f"ticks, so choose a period that is a multiple of {tick_s:g} s"
        )
    return n


@dataclass(frozen=True)
class Schedule:
    physics_step_s: float
    physics_per_tick: int
    ticks_per_frame: int
    frames_per_occupancy: int
    frames_per_attentiveness: int
    ticks_per_trace: int

    @property
    def tick_s(self) -> float:
        return self.physics_per_tick * self.physics_step_s

    @classmethod
    def of(
        cls,
        *,
        physics_step_s: float,
        device_rate_hz: float,
        camera_rate_hz: float,
        occupancy_period_s: float,
        attentiveness_period_s: float,
        trace_rate_hz: float,
    ) -> Schedule:
        """The schedule for these rates; ValueError when one is not whole (see above)."""
        per_tick = whole(
            1.0 / device_rate_hz,
            "LockstepParams.device_rate_hz (its period)",
            physics_step_s,
            "sim timestep_s",
        )
        tick_s = per_tick * physics_step_s
        device = "LockstepParams.device_rate_hz ticks"
        per_frame = whole(
            1.0 / camera_rate_hz, "LockstepParams.camera_rate_hz (its period)", tick_s, device
        )
        frame_s = per_frame * tick_s
        camera = "LockstepParams.camera_rate_hz frames"
        return cls(
            physics_step_s=physics_step_s,
            physics_per_tick=per_tick,
            ticks_per_frame=per_frame,
            frames_per_occupancy=whole(
                occupancy_period_s, "mapper.occupancy_period_s", frame_s, camera
            ),
            frames_per_attentiveness=whole(
                attentiveness_period_s, "memory.publish_period_s", frame_s, camera
            ),
            ticks_per_trace=whole(
                1.0 / trace_rate_hz, "LockstepParams.trace_rate_hz (its period)", tick_s, device
            ),
        )

    def frame_due(self, ticks_done: int) -> bool:
        """Whether the tick that completes ``ticks_done`` ticks renders a frame: the camera's
        frames fall due at the start and every ``ticks_per_frame`` ticks after it, each one
        rendered on the first tick at or after its time (the first frame on the first tick)."""
        return ticks_done == 1 or ticks_done % self.ticks_per_frame == 0

    def occupancy_due(self, frame_index: int) -> bool:
        return frame_index % self.frames_per_occupancy == 0

    def attentiveness_due(self, frame_index: int) -> bool:
        return frame_index % self.frames_per_attentiveness == 0

    def trace_due(self, tick_index: int) -> bool:
        return tick_index % self.ticks_per_trace == 0
