"""``python -m services.camera [--playback FILE | --record FILE] [--config ...] [--connect ...]``.

Exit code 3 with one line when pyrealsense2 is missing, when no device is connected (and no
``--playback``), or when the recording does not exist.
"""

from __future__ import annotations

import dataclasses
import sys


def _extra(parser) -> None:
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--playback", metavar="FILE", help="replay a RealSense recording (.bag/.db3)")
    g.add_argument(
        "--record",
        metavar="FILE",
        help="record the device to FILE while streaming (the extension librealsense asks for)",
    )


def main(argv=None) -> int:
    try:
        from services.camera import realsense
    except ImportError as exc:
        print(f"camera: {exc}", file=sys.stderr)
        return 3
    from common.runtime import run_service
    from services.camera.config import CameraConfig
    from services.camera.node import CameraNode

    def make_node(cfg, rt, args):
        changes = {}
        if args.playback:
            changes["playback_path"], changes["record_path"] = args.playback, ""
        if args.record:
            changes["record_path"] = args.record
        cfg = dataclasses.replace(cfg, **changes)
        if cfg.playback_path:
            from pathlib import Path

            if not Path(cfg.playback_path).is_file():
                raise SystemExit(_fail(f"recording {cfg.playback_path} not found"))
        elif not realsense.devices():
            raise SystemExit(
                _fail(
                    "no RealSense device found: plug one in (USB 3), "
                    "or replay a recording with --playback FILE"
                )
            )
        elif cfg.serial and cfg.serial not in realsense.devices():
            raise SystemExit(
                _fail(
                    f"no RealSense device with serial {cfg.serial} "
                    f"(found {', '.join(realsense.devices())})"
                )
            )
        return CameraNode(cfg, rt)

    return run_service(
        CameraNode,
        CameraConfig,
        argv,
        extra_args=_extra,
        make_node=make_node,
        description="RealSense RGB-D camera -> camera/rgbd",
    )


def _fail(line: str) -> int:
    print(f"camera: {line}", file=sys.stderr)
    return 3


if __name__ == "__main__":
    sys.exit(main())
