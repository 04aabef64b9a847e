"""python -m services.haptics [--config deploy/config/haptics.json5] [--connect ...]"""

import sys

from common.runtime import run_service
from services.haptics.config import HapticsConfig
from services.haptics.node import HapticsNode

if __name__ == "__main__":
    sys.exit(
        run_service(HapticsNode, HapticsConfig, description="AMGPF/GPF/LH haptic force at 1 kHz")
    )
