"""``python -m services.ros2 [--config deploy/config/ros2.json5] [--connect ...]``.

Exit code 3 with one line when rosbags (the extra ``ame[ros2]``) is not installed.
"""

import sys


def main(argv=None) -> int:
    try:
        from services.ros2.node import Ros2Bridge
    except ImportError as exc:
        print(f"ros2: {exc}", file=sys.stderr)
        return 3
    from common.runtime import run_service
    from services.ros2.config import Ros2Config

    return run_service(
        Ros2Bridge,
        Ros2Config,
        argv,
        description="ROS 2 bridge over Zenoh (rmw_zenoh or zenoh-bridge-ros2dds)",
    )


if __name__ == "__main__":
    sys.exit(main())
