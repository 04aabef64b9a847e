"""python -m services.mapper [--config deploy/config/mapper.json5] [--connect ...]"""

import sys

from common.runtime import run_service
from services.mapper.config import MapperConfig
from services.mapper.node import MapperNode

if __name__ == "__main__":
    sys.exit(
        run_service(
            MapperNode,
            MapperConfig,
            description="visible cells with saliency and occupancy map (paper eq. 2)",
        )
    )
