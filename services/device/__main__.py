"""python -m services.device [--config deploy/config/device.json5] [--set backend='"keyboard"']"""

import sys

from common.runtime import run_service
from services.device.backends import DeviceUnavailable
from services.device.config import DeviceConfig
from services.device.node import DeviceNode

if __name__ == "__main__":
    try:
        sys.exit(
            run_service(
                DeviceNode,
                DeviceConfig,
                description="haptic device I/O (1 kHz) and cmd_vel (~100 Hz)",
            )
        )
    except DeviceUnavailable as exc:
        sys.stderr.write(f"device: {exc}\n")
        sys.exit(3)
