"""Compiled (numba) paths of the law: the one place numba is imported (``jit``), the TFA law as
scalar loops shared with the batch simulator (``law``), the whole law for one robot (``one``)
and the agent's sense reply read and answered in one call (``reply``).

Rules:
1. The numpy law (``agents.controller``) stays the definition; each module here says what
   it transcribes, and its tests hold it to that.
2. Importing this package imports nothing; importing a module of it imports numba.
"""
