"""Recording: MCAP files written and read (``mcap_io``), the live recorder of a swarm
(``recorder``), a batch simulation recorded as it runs (``simulation``), the rebuilding of a
file cut off by a crash (``recover``), the derived Foxglove channels (``derived``), output
files (``output``) and the replay of a recording over Zenoh (``replay``).

Rules:
1. Owns the bytes of a recording: its channels, metadata and chunking, and the one rule for
   output files (``output``). Messages stay exactly as on the wire (``protocol.messages``); the
   channels derived for Foxglove (``derived``: ``/world_state``, ``/commands``, ``/scene``)
   take their forms from ``deploy.view``.
2. May import ``protocol``, ``world`` (the scenario model), ``deploy.view`` and
   ``deploy.zenoh``; never the command line (``deploy.cli``, ``deploy.commands``).
"""
