"""Views of a swarm: the Foxglove ``/scene`` of every MCAP (``scene``), the live Foxglove
WebSocket (``live``), figures in the paper's style (``plots``) and animations (``render``).

Rules:
1. Owns how a run looks; it computes no metric of its own (``world.metrics`` does) and writes
   no recording (``deploy.recording`` calls ``scene`` and ``live``).
2. May import ``protocol``, ``agents``, ``world`` and ``deploy.recording`` (to read files);
   never the command line (``deploy.cli``, ``deploy.commands``).
"""
