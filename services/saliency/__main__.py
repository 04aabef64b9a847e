"""python -m services.saliency [--config deploy/config/saliency.json5] [--connect ...]"""

import sys

from common.runtime import run_service
from services.saliency.config import SaliencyConfig
from services.saliency.node import SaliencyNode

if __name__ == "__main__":
    sys.exit(
        run_service(
            SaliencyNode,
            SaliencyConfig,
            description="Itti-Koch-Niebur + depth saliency on every RGB-D frame",
        )
    )
