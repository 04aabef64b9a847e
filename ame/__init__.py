"""AME's applications: the ``ame`` command and what it runs that is not a service.

``ame/`` is the top layer: it may import every service and ``common``, and nothing
imports it (``tests/test_layers.py``). The launcher (``ame up``), the router (``ame
router``), the status tools (``ame status``, ``ame get``), the certificates (``ame
certs``) and the list of service config modules (:mod:`ame.sections`) live here.
"""
