"""The system's step objects, chained in the services' order, without transport.

    frame --> SaliencyStep --> MapperStep --> MemoryStep      (Perception)
    odometry, maps --> HapticsStep --> DeviceStep.io_cycle   (HapticDevice)
        on the simulated Falcon (SimFalconBackend) held by the simulated operator's hand

Each step is the one its node runs; the device's force goes through the same I/O cycle
(``DeviceStep.io_cycle``: update, read the handle, velocity estimate, fresh-force gate,
mapping, clamp) on the same ``sim-falcon`` backend the device node runs with
``device.backend: sim-falcon``. Only the clock differs: the caller passes sim time.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from common.tilegrid import MapWindow
from services.device.backends import DeviceBackend, SimFalconBackend
from services.device.config import DeviceConfig
from services.device.core import DeviceCommand, DeviceSample, DeviceStep
from services.device.falcon_sim import FalconParams, HandParams
from services.eyetracker.config import EyetrackerConfig
from services.haptics.config import HapticsConfig
from services.haptics.core import HapticOutput, HapticsStep
from services.mapper.config import MapperConfig
from services.mapper.core import MapperStep
from services.memory.config import MemoryConfig
from services.memory.core import MemoryStep
from services.saliency.config import SaliencyConfig
from services.saliency.core import SaliencyStep, as_received
from services.study.operator import Percept, SimulatedOperator


@dataclass
class ChainParams:
    """Service configs the lockstep chain uses (the same dataclasses as the services)."""

    saliency: SaliencyConfig = field(default_factory=SaliencyConfig)
    mapper: MapperConfig = field(default_factory=MapperConfig)
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    haptics: HapticsConfig = field(default_factory=HapticsConfig)
    device: DeviceConfig = field(default_factory=DeviceConfig)
    eyetracker: EyetrackerConfig = field(default_factory=EyetrackerConfig)


class Perception:
    """Saliency -> mapper -> memory, as the three services chain them."""

    def __init__(self, cfg: ChainParams):
        self.cfg = cfg
        self.saliency = SaliencyStep(cfg.saliency)
        self.mapper = MapperStep(cfg.mapper)
        self.memory = MemoryStep(cfg.memory)
        self.occ = self.mapper.occ
        self.mem = self.memory.mem
        self.timing = {"saliency": 0.0, "mapper": 0.0, "memory": 0.0}

    @property
    def camera_xy(self) -> tuple[float, float] | None:
        return self.mapper.camera_xy

    def frame(self, stamp_s: float, rgb, depth, K, T_world_camera, saliency=None):
        """One frame through the chain; returns (saliency map, projection or None).
        ``saliency``: a map from another source (the eye tracker's) in place of the image
        saliency."""
        t0 = time.perf_counter()
        if saliency is not None:
            sal = saliency
        else:
            sal = self.saliency.frame(rgb, depth).saliency
            if sal is not None and self.saliency.quantise:  # the node's 8-bit wire
                sal = as_received(sal)
        t1 = time.perf_counter()
        # a rejected frame gets no saliency map; the mapper never maps it (as over Zenoh)
        proj = (
            None
            if sal is None
            else self.mapper.frame(stamp_s, depth, K, T_world_camera, sal).projection
        )
        t2 = time.perf_counter()
        if proj is not None:
            self.memory.visible(
                stamp_s, proj.cells, proj.saliency, self.cfg.mapper.resolution_m, proj.camera_xy
            )
        t3 = time.perf_counter()
        self.timing["saliency"] += t1 - t0
        self.timing["mapper"] += t2 - t1
        self.timing["memory"] += t3 - t2
        return sal, proj

    def occupancy_window(self) -> MapWindow:
        """The window the mapper publishes (around the camera); call after a mapped frame."""
        win = self.mapper.occupancy_window()
        assert win is not None and win.data is not None, "no frame mapped, or too big"
        res = self.cfg.mapper.resolution_m
        return MapWindow(win.data, (win.bounds[0] * res, win.bounds[1] * res), res)

    def attentiveness_window(self) -> MapWindow:
        """The window the memory publishes: around the robot, whose position the memory
        takes from VisibleCells.camera_xy; call after a mapped frame."""
        out = self.memory.window()
        assert out is not None, "no frame mapped yet"
        return out[1]


class OperatorHand:
    """The hand target a SimFalconBackend follows (its ``target(t)`` operator): the
    simulated operator's aim for the coming I/O cycle, set by :class:`HapticDevice`, and its
    stiffness (a hand that co-contracts)."""

    def __init__(self, operator: SimulatedOperator):
        self.operator = operator
        self.aim = np.zeros(3)

    def target(self, _t_s: float) -> np.ndarray:
        return self.aim

    @property
    def hand_stiffness_npm(self) -> float:
        return self.operator.stiffness_npm


@dataclass(frozen=True)
class DeviceTick:
    """What one haptic/device tick did: the haptics output, the force the device rendered
    over the cycle (N, device frame, clamped), the sample it computed for the next cycle
    and the gated velocity command from the handle's new position."""

    haptics: HapticOutput
    rendered: np.ndarray
    sample: DeviceSample | None
    command: DeviceCommand


class HapticDevice:
    """Haptics -> device on one backend: the study's is the simulated Falcon with the
    simulated operator's hand on it (:meth:`operated`).

    One :meth:`tick` is, in order: the haptics tick (its force and status reach the
    device step as a HapticForce does), the operator's hand target from what it sees
    and the force the device renders now, one device I/O cycle (the backend integrates
    the handle under that force and that hand, the device step renders the next force
    from the new position), then the device's safety gate and velocity command.
    """

    def __init__(
        self,
        haptics: HapticsConfig,
        device: DeviceConfig,
        backend: DeviceBackend,
        hand: OperatorHand | None = None,
    ):
        self.haptics = HapticsStep(haptics)
        self.device = DeviceStep(device)  # the config section is the core's DeviceParams
        self.mapping = self.device.mapping
        self.backend, self.hand = backend, hand
        self.force = np.zeros(3)  # what the device renders until the next I/O cycle

    @classmethod
    def operated(
        cls,
        haptics: HapticsConfig,
        device: DeviceConfig,
        operator: SimulatedOperator,
        hand_stiffness_npm: float,
        hand_damping_nspm: float,
    ) -> HapticDevice:
        """On the sim-falcon backend, held by ``operator``'s hand."""
        hand = OperatorHand(operator)
        # 2 ms substeps: the handle+hand resonance (~25 rad/s) is far below their limit
        falcon = SimFalconBackend(
            hand,
            FalconParams(
                workspace_m=device.workspace_m, max_force_n=device.max_force_n, max_substep_s=0.002
            ),
            HandParams(stiffness_npm=hand_stiffness_npm, damping_nspm=hand_damping_nspm),
        )
        return cls(haptics, device, falcon, hand)

    def start(self, now_s: float) -> None:
        """The first I/O cycle: starts the backend's clock (the handle at rest, no force)."""
        self._cycle(0.0, now_s)

    def _cycle(self, dt_s: float, now_s: float) -> DeviceSample | None:
        if self.device.io_cycle(self.backend, dt_s, now_s) is not None:
            return None  # not with the simulated Falcon: it always answers, finite
        sample = self.device.sample
        if sample is not None:
            self.force = np.asarray(sample.force)
        return sample

    def tick(
        self, now_s: float, dt_s: float, see: Callable[[np.ndarray], Percept] | None = None
    ) -> DeviceTick:
        """``see(force)``: the operator's percept with the device force it feels now."""
        out = self.haptics.tick(now_s)
        self.device.haptic_force(out.force, out.status, now_s)
        rendered = self.force
        if self.hand is not None and see is not None:
            self.hand.aim = np.asarray(self.hand.operator.hand_target(see(rendered), dt_s))
        sample = self._cycle(dt_s, now_s)
        return DeviceTick(out, rendered, sample, self.device.command(now_s))
