"""python -m services.console [--config deploy/config/console.json5] [--drive] [--port 8080]"""

import sys

from services.console.main import main

if __name__ == "__main__":
    sys.exit(main())
