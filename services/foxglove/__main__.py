"""python -m services.foxglove [--config deploy/config/foxglove.json5] [--set port=8765]"""

import sys

from services.foxglove.main import main

if __name__ == "__main__":
    sys.exit(main())
