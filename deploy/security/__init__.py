"""Security of the ``secure`` and ``tls`` profiles: access rules (``acl``), X.509 certificates
(``certs``) and the private credentials of a ``tfa spawn`` (``credentials``).

Rules:
1. Owns identities, passwords, certificates and access rules; it starts no process.
2. May import ``protocol`` and ``deploy.zenoh``; never the command line (``deploy.cli``,
   ``deploy.commands``).
"""
