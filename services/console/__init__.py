"""Operator console: a local web page with the live view, the maps and browser driving."""
