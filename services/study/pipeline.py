"""The whole AME loop in one process, in lockstep, faster than real time.

It calls the same step objects, with the same config sections and in the same
order, as the distributed services do over Zenoh (no node module, no Zenoh here):

    sim (SimCore) --frame--> SaliencyStep --> MapperStep --> MemoryStep
        --> HapticsStep --> DeviceStep.io_cycle on the sim-falcon backend
        <-- simulated operator's hand

What differs from the live system is only the clock and the transport: here
everything advances when the loop says so (sim time), so a trial takes as long as
the CPU needs, and the same seeds give the same trial. The decisions (frame
ordering, clock resets, stale inputs, which window is published, the device's
velocity estimate, fresh-force gate and safety gate) are the steps', so they are
the services' own; ``tests/test_study_equivalence.py`` checks that the transport
(encoding, joining frames with their saliency, publishing) loses nothing on the
same recorded input.

The pieces, by concern (this module gathers their names for the rest of the study):

* services/study/chain.py: the step objects in the services' order (``ChainParams``,
  ``Perception``: saliency -> mapper -> memory; ``HapticDevice``: haptics -> device
  on the simulated Falcon);
* services/study/schedule.py: the rates, from the services' own config fields, in
  whole ticks (physics 2.5 ms; device ``device_rate_hz``, 100 Hz; camera
  ``camera_rate_hz``, 10 Hz; ``mapper.occupancy_period_s``, 0.5 s;
  ``memory.publish_period_s``, 0.1 s);
* services/study/trial.py: one trial (``TrialSpec``, ``LockstepParams``,
  ``LockstepTrial``, ``TrialResult``): runs the chain on the schedule; the metrics and
  the trace observe each tick.
"""

from __future__ import annotations

from services.study.chain import ChainParams, Perception
from services.study.trial import (
    ENV_ALIASES,
    GAZE_MODES,
    GazeSaliency,
    LockstepParams,
    LockstepTrial,
    TrialResult,
    TrialSpec,
    env_name,
    gpf_at_area_centres,
    haptic_mode,
    task_from_sim,
)

__all__ = [
    "ENV_ALIASES",
    "GAZE_MODES",
    "ChainParams",
    "GazeSaliency",
    "LockstepTrial",
    "Perception",
    "LockstepParams",
    "TrialResult",
    "TrialSpec",
    "env_name",
    "gpf_at_area_centres",
    "haptic_mode",
    "task_from_sim",
]
