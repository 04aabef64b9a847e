"""python -m services.memory [--config deploy/config/memory.json5] [--connect ...]"""

import sys

from common.runtime import run_service
from services.memory.config import MemoryConfig
from services.memory.node import MemoryNode

if __name__ == "__main__":
    sys.exit(
        run_service(
            MemoryNode,
            MemoryConfig,
            description="TBRS attentiveness memory (paper eqs. 3-5) over Zenoh",
        )
    )
