"""The ``ame`` command (filled in below)."""
def main(argv=None):
    raise SystemExit("ame: not yet")
