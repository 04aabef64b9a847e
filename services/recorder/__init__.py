"""The recorder: every AME key to an MCAP file (``ame record``), and back (``ame replay``)."""
