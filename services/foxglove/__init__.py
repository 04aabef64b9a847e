"""Foxglove live view and recordings of AME (optional extra ``ame[foxglove]``)."""
