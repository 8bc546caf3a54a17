"""Zenoh configuration: the deployment profiles (``local.json5``, ``secure.json5``,
``tls.json5``, shipped as package data) and the one place flags become a ``zenoh.Config``
(``config``).

Rules:
1. Owns session configuration only; it opens no session.
2. May import ``protocol``; never the command line (``deploy.cli``, ``deploy.commands``).
"""
