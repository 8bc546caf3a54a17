"""The top layer: the ``tfa`` command line over one subpackage per role.

Rules:
1. The command line is ``cli.py`` (the dispatcher), ``cli_args.py`` (flags shared by several
   commands), ``child.py`` (a part of a launched swarm) and ``commands/`` (one thin module per
   ``tfa`` subcommand: parse flags, call a role, print, exit status).
2. The roles: ``recording``, ``view``, ``analysis``, ``launch``, ``security``, ``zenoh`` and
   ``bench``; each ``__init__`` says what it owns and may import. A role never imports the
   command line (``tests/test_layers.py`` checks it).
3. Imports any layer below (``world``, ``agents``, ``protocol``); nothing below imports it.
"""
