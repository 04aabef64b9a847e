"""``python -m ame <command>``: the same as the ``ame`` command."""

from ame.cli import main

raise SystemExit(main())
