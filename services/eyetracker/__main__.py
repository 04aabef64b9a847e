"""python -m services.eyetracker [--config deploy/config/eyetracker.json5] [--connect ...]"""

import sys

from common.runtime import run_service
from services.eyetracker.config import EyetrackerConfig
from services.eyetracker.node import EyetrackerNode
from services.eyetracker.sources import GazeSourceError

if __name__ == "__main__":
    try:
        code = run_service(
            EyetrackerNode,
            EyetrackerConfig,
            description="foveal-Gaussian saliency from measured gaze",
        )
    except GazeSourceError as exc:
        print(f"eyetracker: {exc}", file=sys.stderr)
        code = 2
    sys.exit(code)
